"""Build test programs as text."""


def body(*lines: str) -> str:
    """A program `def prog(): <lines> end`, each line indented by two spaces."""
    return "def prog():\n" + "".join(f"  {line}\n" for line in lines) + "end\n"
