"""What `cellocc batch SCORES...` names: files, folders (recursively) and list files, as `Input`s.

Every input gets a dataset name, unique within the batch and stable from run to run (resuming
finds its folder again): a folder's scores are named by their path inside the folder
(`a/x.mid` -> `a__x`), a file or a list entry by its stem; a name that two inputs would share
(compared without case, for case-insensitive file systems) gets the first 8 hex digits of the
sha256 of the input's absolute path appended (`x-1a2b3c4d`).
"""
from __future__ import annotations

import hashlib
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from compiler.errors import CelloccError

MIDI_SUFFIXES = (".mid", ".midi")
# Collected from folders, and accepted, so that a corpus of MusicXML files is reported score by
# score as unsupported rather than silently skipped while no MusicXML frontend reads them.
MUSICXML_SUFFIXES = (".musicxml", ".xml", ".mxl")
SCORE_SUFFIXES = MIDI_SUFFIXES + MUSICXML_SUFFIXES
MAX_LIST_BYTES = 16 << 20
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")
_NOTE_TAG = re.compile(rb"<note[\s>]")  # not <notations> or <notehead>
_MAX_XML_BYTES = 64 << 20  # an .mxl member read to count its notes


@dataclass(frozen=True, slots=True)
class Input:
    """One score of the batch: the path as given (relative to the working folder or absolute), its name."""

    path: str
    name: str


def readable_suffixes() -> frozenset[str]:
    """The suffixes the compiler's frontends read: MIDI, and MusicXML's where its frontend
    (compiler.frontend.musicxml, issue 13) is part of this cellocc."""
    try:
        from compiler.frontend.musicxml import SUFFIXES
    except ModuleNotFoundError as exc:
        if exc.name != "compiler.frontend.musicxml":
            raise
        SUFFIXES = ()
    return frozenset(MIDI_SUFFIXES) | frozenset(s.lower() for s in SUFFIXES)


def collect_inputs(args: list[str], list_files: list[str] = ()) -> list[Input]:
    """Inputs in the order given (a folder's sorted by path); duplicates (the same file twice) once.
    CelloccError for a path that does not exist, a folder without scores, a bad list file."""
    found: list[tuple[Path, str]] = []  # (path, name candidate)
    for a in args:
        if a.startswith("@") and len(a) > 1:
            found += _from_list(a[1:])
        else:
            found += _from_path(Path(a))
    for lf in list_files:
        found += _from_list(lf)
    seen: set[Path] = set()
    unique: list[tuple[Path, str]] = []
    for p, cand in found:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append((p, cand))
    if not unique:
        raise CelloccError("no scores given: name files, folders or a list file (@list.txt)")
    counts = Counter(cand.lower() for _, cand in unique)
    return [Input(str(p), cand if counts[cand.lower()] == 1 else f"{cand}-{_path_hash(p)}") for p, cand in unique]


def _from_path(p: Path) -> list[tuple[Path, str]]:
    if p.is_dir():
        files = sorted(f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in SCORE_SUFFIXES
                       and not any(part.startswith(".") for part in f.relative_to(p).parts))
        if not files:
            raise CelloccError(f"no scores in this folder (looked for {', '.join(SCORE_SUFFIXES)} files, recursively)",
                               path=str(p))
        return [(f, _safe("__".join(f.relative_to(p).with_suffix("").parts))) for f in files]
    if p.is_file():
        return [(p, _safe(p.stem))]
    raise CelloccError("no such file or folder", path=str(p))


def _from_list(list_path: str) -> list[tuple[Path, str]]:
    """A list file: one score path per line, `#` comments, blank lines skipped; relative paths are
    relative to the list file's folder. A listed folder is taken as on the command line."""
    lp = Path(list_path)
    try:
        with open(lp, "rb") as f:
            raw = f.read(MAX_LIST_BYTES + 1)
    except OSError as exc:
        raise CelloccError(f"cannot read list file: {exc.strerror}", path=list_path) from None
    if len(raw) > MAX_LIST_BYTES:
        raise CelloccError(f"list file over {MAX_LIST_BYTES >> 20} MB", path=list_path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CelloccError(f"list file is not UTF-8 (byte {exc.start})", path=list_path) from None
    out: list[tuple[Path, str]] = []
    for number, line in enumerate(text.splitlines(), 1):
        entry = line.split("#", 1)[0].strip()
        if not entry:
            continue
        p = Path(entry)
        if not p.is_absolute():
            p = lp.parent / p
        try:
            out += _from_path(p)
        except CelloccError as exc:
            raise CelloccError(exc.one_line(), path=f"{list_path}:line {number}") from None
    return out


def _safe(name: str) -> str:
    s = _UNSAFE.sub("_", name).strip("._") or "score"
    return s[:120]


def _path_hash(p: Path) -> str:
    return hashlib.sha256(str(p.resolve()).encode("utf-8", "surrogateescape")).hexdigest()[:8]


def file_sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def estimated_notes(path: str) -> int:
    """About how many notes a compile of the score plays, to dispatch the longest first (a compile
    and its verify take about 60 ms a note on this machine: Twinkle 42 notes 4.0 s, the
    conductor étude 27 notes 2.4 s): a MIDI file's largest track's note-ons (read by cellocc's own
    SMF reader, milliseconds a file), a MusicXML file's written <note> elements (a repeat plays
    more). 0 for what cannot be read
    (its task fails fast)."""
    try:
        data = Path(path).read_bytes()
        suffix = Path(path).suffix.lower()
        if suffix in MIDI_SUFFIXES:
            from compiler.frontend.smf import MAX_FILE_BYTES, parse_smf

            if len(data) > MAX_FILE_BYTES:
                return 0
            tracks = parse_smf(data, path, max_note_ons=1 << 20).tracks
            return max((sum(on for _t, on, *_ in tr.notes) for tr in tracks), default=0)
        if suffix == ".mxl":
            import io
            import zipfile

            with zipfile.ZipFile(io.BytesIO(data)) as z:
                return sum(len(_NOTE_TAG.findall(z.read(i))) for i in z.infolist()
                           if i.filename.endswith((".xml", ".musicxml")) and i.file_size < _MAX_XML_BYTES)
        return len(_NOTE_TAG.findall(data))
    except Exception:  # noqa: BLE001 - a damaged file: its own task says what is wrong
        return 0
