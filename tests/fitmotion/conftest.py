"""The robot tests' in-process `cellocc ARGV` runner."""
from robot.conftest import run  # noqa: F401  (a fixture)
