"""MusicXML (.musicxml, .xml, .mxl) -> score IR, read with music21 (imported here only: ~1 s).

What is read, and how (README, MusicXML scores):
- one part: the only single-staff part with notes, or --part N|NAME;
- ties merged (stripTies), repeats and endings unfolded (expandRepeats);
- up-bow/down-bow marks (on chords too), slurs as groups, staccato/accent/tenuto/portato;
- a dynamic level per note (the prevailing mark, mf before any), hairpins as per-note start and end
  levels from the wedge's offsets (music21's wedge spanner holds only its first note);
- the tempo map from metronome marks and <sound tempo> (120 quarter notes a minute before any);
- fermatas: the note (or rest) lasts score_limits.fermata_factor times its written length;
- grace notes are dropped with a warning (they would steal time the planner cannot give);
- chords follow --chords (error; double: double stops and broken chords, compiler/frontend/chords.py; or keep
  the top or bottom note with a diagnostic);
- two voices in a measure are refused with the measure named.

Bounded: the file, an .mxl's members and its unzipped score are capped before parsing, an XML file
that declares entities is refused (no entity expansion ever reaches the parser), the part is chosen on
the XML tree and music21 reads it alone, at most MAX_PART_NOTES notes.
"""
from __future__ import annotations

import bisect
import hashlib
import io
import math
import re
import warnings
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from compiler.errors import Diagnostic, Level, MusicXmlError, ScoreError, Where, quoted, sanitise_line
from compiler.frontend.chords import ChordPart, chord_parts
from compiler.frontend.midi import checked_read_options
from compiler.ir.common import Bow, ScoreSeconds, note_name
from compiler.ir.score import (Articulation, Dynamic, Hairpin, HairpinKind, Score, ScoreNote, TempoChange,
                               TimeSignature)

if TYPE_CHECKING:
    from compiler.rig import ScoreLimits

SUFFIXES = (".musicxml", ".xml", ".mxl")
# A cello part, even a long one, is a few hundred kB of MusicXML (a full orchestral score a few MB).
MAX_FILE_BYTES = 8_000_000
MAX_UNZIPPED_BYTES = 40_000_000
MAX_ZIP_MEMBERS = 1000
# music21's reading time grows with the square of a part's length: 4,000 notes took 9 s of CPU at load 10
# here; a cello part (a Bach suite's prelude: ~650 notes) is far below this.
MAX_PART_NOTES = 10_000
LOWEST_PITCH = 36  # C2, the open C string
DEFAULT_QUARTER_BPM = 120.0  # MusicXML's default tempo
DEFAULT_DYNAMIC = Dynamic.MF
# A hairpin with no written level at its end moves this many steps (p -> mp is one step).
HAIRPIN_STEPS = 1.0
_EPS = 1e-9

# music21 class names -> articulation (names, not classes: music21 is imported lazily).
_ARTICULATIONS = {"Staccato": Articulation.STACCATO, "Staccatissimo": Articulation.STACCATO,
                  "Spiccato": Articulation.STACCATO, "Accent": Articulation.ACCENT,
                  "StrongAccent": Articulation.ACCENT, "Tenuto": Articulation.TENUTO,
                  "DetachedLegato": Articulation.PORTATO}
_DYNAMICS = {**{d.value: d for d in Dynamic if d not in (Dynamic.SF, Dynamic.FP)},
             "sf": Dynamic.SF, "sfz": Dynamic.SF, "sffz": Dynamic.SF, "fz": Dynamic.SF, "rfz": Dynamic.SF,
             "rf": Dynamic.SF, "sfp": Dynamic.FP, "sfpp": Dynamic.FP, "fp": Dynamic.FP,
             "pppp": Dynamic.PPP, "ppppp": Dynamic.PPP, "ffff": Dynamic.FFF, "fffff": Dynamic.FFF}


def is_musicxml(path: str | Path) -> bool:
    return Path(path).suffix.lower() in SUFFIXES


@dataclass(frozen=True, slots=True)
class _Written:
    """What the part says about one note before repeats are unfolded (kept on the note's editorial)."""

    dynamic: Dynamic
    hairpin: tuple[HairpinKind, float, float] | None  # kind, level at the note's start and end
    slur: int | None  # index of the written slur
    slur_first: bool
    fermata: bool  # on the note or on a note tied to it (stripTies keeps the first note's marks)


def read_musicxml(path: str | Path, *, part: str | None = None, chords: str = "error", tempo_scale: float = 1.0,
                  limits: ScoreLimits | None = None) -> tuple[Score, list[Diagnostic]]:
    """Read one part of a MusicXML file into a monophonic score; raises MusicXmlError/ScoreError with the place."""
    limits = checked_read_options(chords, tempo_scale, limits)
    p = str(path)
    data = _read_bounded(path, p)
    digest = hashlib.sha256(data).hexdigest()
    key = (digest, part, chords, limits)
    if key not in _PARSED:
        _PARSED[key] = _parse(data, part, chords, limits, p)
        while len(_PARSED) > _PARSED_KEPT:
            del _PARSED[next(iter(_PARSED))]
    title, number, name, played, check_diags = _PARSED[key]
    diags = list(check_diags)
    notes, tempo_map, sigs = _line(played, chords, tempo_scale, limits, p, diags)
    score = Score(source_path=p, source_sha256=digest, title=title, track=number, track_name=name, notes=notes,
                  tempo_scale=tempo_scale, time_signatures=sigs, tempo_map=tempo_map)
    return score, diags


# Parts read, by the file's digest and what was asked of it: a tempo search reads its score once per
# trial tempo, and music21 takes a second or more for what differs only in the tempo scale.
_PARSED: dict[tuple, tuple] = {}
_PARSED_KEPT = 2  # a tempo search reads one file; a long part in music21 is tens of MB


def _parse(data: bytes, part: str | None, chords: str, limits: ScoreLimits, p: str):
    """(title, part number, part name, the part in played order, diagnostics) of a MusicXML file's bytes."""
    xml = _score_xml(data, p)
    root = _xml_root(xml, p)
    number, name, xml_part = _choose_part(root, part, p)
    notes = sum(1 for n in xml_part.iter("note") if n.find("rest") is None)
    if notes > MAX_PART_NOTES:  # refused before music21 spends time on them (score_limits.max_notes: below)
        raise ScoreError(f"part {number} holds {notes} notes, more than the {MAX_PART_NOTES} cellocc reads from one "
                         "MusicXML part; split the score", path=p)
    from music21.musicxml.xmlToM21 import MusicXMLImporter

    diags: list[Diagnostic] = []
    # music21 reads the chosen part alone (its reading time grows with the square of a part's measures);
    # what its converter does with MusicXML text, on the tree already checked (no cache on disk). Its
    # warnings become diagnostics (stderr stays one line per message), the one naming a failed measure, the place.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            importer = MusicXMLImporter()
            importer.xmlRootToScore(_one_part(root, xml_part), importer.stream)
            m21 = importer.stream
            chosen = m21.parts[0]
        except Exception as exc:  # music21 raises many kinds on damaged MusicXML
            measure = next((m.group(1) for w in caught if (m := re.search(r"in m\. (\S+) in part", str(w.message)))),
                           None)
            raise MusicXmlError(f"music21 cannot read {'measure ' + sanitise_line(measure, 20) if measure else 'the score'}"
                                f" ({type(exc).__name__}: {sanitise_line(exc)}); check it in the notation program and "
                                "export it again", path=p) from None
    diags += [Diagnostic(Level.INFO, "music21", f"music21: {sanitise_line(w.message)}") for w in caught]
    title = sanitise_line((m21.metadata.title if m21.metadata is not None else None) or "")
    _check_part(chosen, chords, limits, p, diags)
    _annotate(chosen, _wedges_q(xml_part))
    return title, number, name, _unfold(chosen, p), tuple(diags)


def _one_part(root: ET.Element, xml_part: ET.Element) -> ET.Element:
    """A score of the chosen part alone, with the file's titles and the other parts' tempo marks."""
    one = ET.Element(root.tag, root.attrib)
    one.extend(el for el in root if el.tag in ("work", "movement-number", "movement-title", "identification"))
    plist = ET.SubElement(one, "part-list")
    plist.extend(sp for sp in root.iter("score-part") if sp.get("id") == xml_part.get("id"))
    one.append(_with_tempo_marks(root, xml_part))
    return one


def _read_bounded(path: str | Path, p: str) -> bytes:
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise MusicXmlError(f"cannot read file: {exc.strerror or exc}", path=p) from None
    if len(data) > MAX_FILE_BYTES:
        raise MusicXmlError(f"the file is over {MAX_FILE_BYTES // 1_000_000} MB, more than any cello part; "
                            "export the cello part alone", path=p)
    return data


def _score_xml(data: bytes, p: str) -> bytes:
    """The score's XML: the file itself, or the rootfile of a compressed .mxl (a zip)."""
    if not data.startswith(b"PK\x03\x04"):
        return data
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
        infos = zf.infolist()
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise MusicXmlError(f"a damaged .mxl archive ({sanitise_line(exc)}); export it again", path=p) from None
    if len(infos) > MAX_ZIP_MEMBERS or sum(i.file_size for i in infos) > MAX_UNZIPPED_BYTES:
        raise MusicXmlError(f"the .mxl archive unpacks to more than {MAX_UNZIPPED_BYTES // 1_000_000} MB or "
                            f"{MAX_ZIP_MEMBERS} files, more than any score; is it the right file?", path=p)
    names = {i.filename for i in infos}
    root = None
    if "META-INF/container.xml" in names:
        try:
            container = ET.fromstring(_member(zf, "META-INF/container.xml", p))
        except ET.ParseError:
            container = None
        if container is not None:
            for el in container.iter():
                if el.tag.rsplit("}", 1)[-1] == "rootfile" and el.get("full-path") in names:
                    root = el.get("full-path")
                    break
    if root is None:
        candidates = sorted(n for n in names if not n.startswith("META-INF/")
                            and n.lower().endswith((".musicxml", ".xml")))
        root = candidates[0] if candidates else None
    if root is None:
        raise MusicXmlError("the .mxl archive holds no score (no rootfile in META-INF/container.xml, no .musicxml "
                            "or .xml file); export the score again as MusicXML", path=p)
    return _member(zf, root, p)


def _member(zf: zipfile.ZipFile, name: str, p: str) -> bytes:
    try:
        with zf.open(name) as f:
            data = f.read(MAX_UNZIPPED_BYTES + 1)  # the header's size may lie: the read is bounded too
    except (zipfile.BadZipFile, OSError, RuntimeError, NotImplementedError, EOFError) as exc:
        raise MusicXmlError(f"cannot unpack {quoted(name)} from the .mxl archive ({sanitise_line(exc)})",
                            path=p) from None
    if len(data) > MAX_UNZIPPED_BYTES:
        raise MusicXmlError(f"{quoted(name)} unpacks to more than {MAX_UNZIPPED_BYTES // 1_000_000} MB", path=p)
    return data


def _xml_root(xml: bytes, p: str) -> ET.Element:
    """Well-formed MusicXML, declaring no entities (so no expansion can blow up), before music21 sees it."""
    head = xml[:4096].lstrip()
    if b"<!ENTITY" in xml:
        raise MusicXmlError("the file declares XML entities, which MusicXML never needs; refused (an entity can "
                            "expand without bound)", path=p)
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        line, col = exc.position
        what = "is not XML" if not head.startswith(b"<") else f"is not well-formed XML (line {line}, column {col})"
        why = re.sub(r": line \d+, column \d+$", "", str(exc))
        raise MusicXmlError(f"the file {what}: {sanitise_line(why)}; is it a MusicXML export?", path=p) from None
    if root.tag == "score-timewise":
        raise MusicXmlError("a timewise MusicXML score (<score-timewise>), which music21 does not read; export it "
                            "as (partwise) MusicXML", path=p)
    if root.tag != "score-partwise":
        raise MusicXmlError(f"the XML's root is <{sanitise_line(root.tag, 40)}>, not <score-partwise>: not a "
                            "MusicXML score", path=p)
    return root


def _choose_part(root: ET.Element, wanted: str | None, p: str) -> tuple[int, str, ET.Element]:
    """(number from 1, name, <part>): the only single-staff part with notes, or the one --part names.
    Parts are numbered as the file lists them (a piano's two staves are one part)."""
    names = {sp.get("id"): sanitise_line(sp.findtext("part-name") or "", 60) for sp in root.iter("score-part")}
    rows = []
    for i, xp in enumerate(root.findall("part"), start=1):
        staves = max((_int(st.text) for st in xp.iter("staves")), default=1)
        notes = sum(1 for n in xp.iter("note") if n.find("rest") is None)
        rows.append((i, names.get(xp.get("id"), ""), xp, staves, notes))

    def label(i: int, name: str) -> str:
        return f"part {i}{' ' + repr(name) if name else ''}"

    def listing() -> str:
        return "; ".join(f"{label(i, nm)}: {n} notes{f' on {st} staves' if st > 1 else ''}"
                         for i, nm, _, st, n in rows)

    if not any(r[4] for r in rows):
        raise ScoreError("the score has no notes", path=p)
    if wanted is None:
        single = [r for r in rows if r[3] == 1 and r[4]]
        if len(single) == 1:  # a cello part beside a piano's two staves
            return single[0][:3]
        raise ScoreError(f"{sum(1 for r in rows if r[4])} parts carry notes; choose one with --part N or NAME: "
                         f"{listing()}", path=p)
    for i, nm, xp, st, n in rows:
        if wanted.strip() == str(i) or (nm and wanted.strip().lower() == nm.lower()):
            if not n:
                raise ScoreError(f"{label(i, nm)} has no notes; valid: {listing()}", path=p)
            if st > 1:
                raise ScoreError(f"{label(i, nm)} has {st} staves; cellocc plays a single-staff part: "
                                 f"valid: {listing()}", path=p)
            return i, nm, xp
    raise ScoreError(f"--part {quoted(wanted)} matches no part; valid: {listing()}", path=p)


def _int(text: str | None) -> int:
    try:
        return int((text or "").strip())
    except ValueError:
        return 1


def _place(el, measure) -> Where:
    beat = None
    try:
        beat = float(el.beat)
    except Exception:  # no time signature in context
        pass
    return Where(bar=measure.number if measure is not None else None, beat=beat)


def _check_part(part, chords: str, limits: ScoreLimits, p: str, diags: list[Diagnostic]) -> None:
    """Voices, chords, range and grace notes, refused or noted in written order (bar and beat named)."""
    from music21 import stream

    count = 0
    for m in part.getElementsByClass(stream.Measure):
        voiced = [v for v in m.voices if v.notes]
        if len(voiced) > 1:
            second = voiced[1].notes[0]
            raise ScoreError(f"measure {m.number} has {len(voiced)} voices with notes; cellocc plays one line and "
                             "has no rule for choosing a voice: write the cello line as one voice in this measure",
                             path=p, where=_place(second, m))
        for el in m.recurse().notes:
            count += 1
            if count > limits.max_notes:
                raise ScoreError(f"the part has more notes than the rig's score_limits.max_notes ({limits.max_notes}); "
                                 "split the score, or raise the limit in the rig file", path=p, where=_place(el, m))
            pitches = [q.midi for q in el.pitches]
            if not pitches:
                raise ScoreError("an unpitched (percussion) note: not a cello part; choose the cello part with --part",
                                 path=p, where=_place(el, m))
            if el.isChord and len(set(pitches)) > 1 and chords == "error":
                raise ScoreError(f"chord {', '.join(note_name(q) for q in sorted(pitches))}: use --chords double to "
                                 "play it (double stops, broken chords), or --chords top or --chords bottom to keep "
                                 "one note", path=p, where=_place(el, m))
            if el.isChord and len(set(pitches)) > 1 and chords == "double":
                chord_parts(pitches, 1.0, p, _place(el, m))  # refused here, in written order, if unplayable
            kept = _kept_pitch(pitches, chords)
            if kept < LOWEST_PITCH:
                raise ScoreError(f"{note_name(kept)} is below C2, the cello's open C string; transpose the part or "
                                 "choose the cello part with --part", path=p, where=_place(el, m))
            if not 0 <= kept <= 127:
                raise ScoreError(f"pitch {kept} is outside MIDI's 0..127", path=p, where=_place(el, m))


def _kept_pitch(pitches: list[int], chords: str) -> int:
    return min(pitches) if chords == "bottom" else max(pitches)


def _annotate(part, wedges: list[tuple[HairpinKind, float, float]]) -> None:
    """Dynamics, hairpins and slurs on each written note (editorial 'cellocc'), in written order:
    what expandRepeats copies with the note."""
    from music21 import dynamics

    flat = part.flatten()
    events = sorted(((float(el.offset), 0 if isinstance(el, dynamics.Dynamic) else 1, i, el)
                     for i, el in enumerate(flat.getElementsByClass(["Dynamic", "NotRest"]))),
                    key=lambda e: e[:3])
    marks: list[tuple[float, Dynamic]] = []  # (offset, the mark written there)
    level_at: dict[int, Dynamic] = {}
    prevailing, pending = DEFAULT_DYNAMIC, None  # an sf/fp applies to the next note only
    for off, kind, _, el in events:
        if kind == 0:
            d = _DYNAMICS.get(str(el.value).lower())
            if d is None:
                continue
            if d in (Dynamic.SF, Dynamic.FP):
                pending = (off, d)
                if d is Dynamic.FP:
                    prevailing = Dynamic.P
            else:
                prevailing, pending = d, None
            marks.append((off, d))  # a hairpin into an sf or fp aims at its attack
            continue
        if pending is not None and pending[0] <= off + _EPS:
            level_at[id(el)] = pending[1]
            pending = None
        else:
            level_at[id(el)] = prevailing
    mark_offsets = [m[0] for m in marks]

    def level_after(off: float) -> Dynamic | None:
        i = bisect.bisect_left(mark_offsets, off - _EPS)
        return marks[i][1] if i < len(marks) and marks[i][0] <= off + _EPS else None

    notes = [el for _, kind, _, el in events if kind == 1]
    note_q = [float(n.offset) for n in notes]  # sorted

    def between(lo: float, hi: float, *, closed: bool) -> list:
        """Notes starting in [lo, hi) (closed: [lo, hi])."""
        a = bisect.bisect_left(note_q, lo - _EPS)
        b = bisect.bisect_right(note_q, hi + _EPS) if closed else bisect.bisect_left(note_q, hi - _EPS)
        return notes[a:b]

    hairpins: dict[int, tuple[HairpinKind, float, float]] = {}
    for kind, start, end in wedges:
        covered = between(start, end, closed=False)
        if not covered:
            continue
        first = level_at[id(covered[0])].level
        target = level_after(end)
        sign = 1.0 if kind is HairpinKind.CRESCENDO else -1.0
        last = target.level if target is not None and (target.level - first) * sign > 0 else \
            min(8.0, max(1.0, first + sign * HAIRPIN_STEPS))
        span = max(end - start, _EPS)
        for n in covered:
            a = (float(n.offset) - start) / span
            b = min(1.0, (float(n.offset) + float(n.quarterLength) - start) / span)
            hairpins[id(n)] = (kind, first + (last - first) * a, first + (last - first) * b)
    slur_of: dict[int, tuple[int, bool]] = {}
    slurs = sorted(flat.spanners.getElementsByClass("Slur"), key=lambda s: -len(s.getSpannedElements()))
    for k, sl in enumerate(slurs):  # the longest slur wins where slurs nest (a phrase mark over bowing slurs)
        members = [e for e in sl.getSpannedElements() if e.isNote or e.isChord]
        if not members:
            continue
        lo, hi = float(members[0].offset), float(members[-1].offset)
        inside = between(lo, hi, closed=True)
        for j, n in enumerate(inside):
            slur_of.setdefault(id(n), (k, j == 0))
    held: set[int] = set()  # first notes of tied chains with a fermata on any of their notes
    chain = None
    for n in notes:
        tie = n.tie.type if n.tie is not None else None
        if tie in ("stop", "continue") and chain is not None and _has_fermata(n):
            held.add(id(chain))
        if tie == "start":
            chain = n
        elif tie in (None, "stop"):
            chain = None
    for n in notes:
        hp = hairpins.get(id(n))
        sl = slur_of.get(id(n))
        n.editorial["cellocc"] = _Written(level_at[id(n)], hp, sl[0] if sl else None, bool(sl and sl[1]),
                                          _has_fermata(n) or id(n) in held)


def _has_fermata(el) -> bool:
    return any(type(x).__name__ == "Fermata" for x in el.expressions)


def _walk(xml_part: ET.Element):
    """(measure index, element, its offset in the measure, the furthest offset reached after it [quarter
    notes], the divisions in force) for each child of each measure, in written order: MusicXML places by
    <duration>, <backup> and <forward> in the divisions of the latest <attributes>."""
    def duration(el) -> float:  # music21 read these already; a value it tolerated counts as 0 here
        try:
            x = float(el.findtext("duration") or 0)
        except ValueError:
            return 0.0
        return x if math.isfinite(x) else 0.0

    divisions = 1.0
    for k, measure in enumerate(xml_part.iter("measure")):
        pos = longest = 0.0  # divisions from the measure's start
        for el in measure:
            if el.tag == "attributes" and el.find("divisions") is not None:
                try:
                    divisions = float(el.findtext("divisions"))
                except ValueError:
                    pass
                divisions = divisions if math.isfinite(divisions) and divisions > 0 else 1.0
            at = pos / divisions
            if el.tag == "note" and el.find("chord") is None and el.find("grace") is None:
                pos += duration(el)
            elif el.tag == "backup":
                pos -= duration(el)
            elif el.tag == "forward":
                pos += duration(el)
            longest = max(longest, pos)
            yield k, el, at, longest / divisions, divisions


def _wedges_q(xml_part: ET.Element) -> list[tuple[HairpinKind, float, float]]:
    """The part's wedges as (kind, start, stop) offsets [quarter notes, written order], from the XML:
    music21's wedge spanner loses a stop written before a measure's first note."""
    open_: dict[str, tuple[HairpinKind, float]] = {}
    out = []
    measure_q, current, length_q = 0.0, 0, 0.0
    for k, el, at_q, reached_q, _ in _walk(xml_part):
        if k != current:
            measure_q, current = measure_q + length_q, k
        length_q = reached_q
        if el.tag == "direction":
            at = measure_q + at_q
            for w in el.iter("wedge"):
                kind, number = w.get("type"), w.get("number", "1")
                if kind in ("crescendo", "diminuendo"):
                    open_[number] = (HairpinKind.CRESCENDO if kind == "crescendo" else HairpinKind.DIMINUENDO, at)
                elif kind == "stop" and number in open_:
                    k_, start = open_.pop(number)
                    out.append((k_, start, at))
    return out


def _tempo_marks(root: ET.Element, xml_part: ET.Element) -> dict[int, list[tuple[float, ET.Element]]]:
    """{measure index: [(offset [quarter notes], a <direction> of the tempo alone)]} of the other parts:
    a notation program writes the score's tempo marks in its top part only."""
    out: dict[int, list[tuple[float, ET.Element]]] = {}
    for other in root.findall("part"):
        if other is xml_part:
            continue
        for k, el, at_q, _, _ in _walk(other):
            if el.tag != "direction":
                continue
            sound = el.find("sound")
            metronomes = [dt for dt in el.findall("direction-type") if dt.find("metronome") is not None]
            if metronomes or (sound is not None and sound.get("tempo") is not None):
                d = ET.Element("direction")
                d.extend(metronomes)
                if sound is not None and sound.get("tempo") is not None:
                    ET.SubElement(d, "sound", tempo=sound.get("tempo"))
                out.setdefault(k, []).append((at_q, d))
    return out


def _with_tempo_marks(root: ET.Element, xml_part: ET.Element) -> ET.Element:
    """A copy of the chosen part with the other parts' tempo marks at their places: each after the
    measure's leading <attributes> and <print>, reached by a <forward> and left by a <backup>."""
    marks = _tempo_marks(root, xml_part)
    if not marks:
        return xml_part
    import copy

    part = copy.deepcopy(xml_part)
    measures = list(part.iter("measure"))
    divisions = {}  # measure index -> divisions after its leading attributes
    for k, el, _, _, div in _walk(part):
        if k not in divisions and el.tag not in ("attributes", "print"):
            divisions[k] = div
    for k, found in sorted(marks.items()):
        if k >= len(measures):
            continue
        measure = measures[k]
        lead = next((i for i, el in enumerate(measure) if el.tag not in ("attributes", "print")), len(measure))
        added = []
        for at_q, d in found:
            ticks = round(at_q * divisions.get(k, 1.0))
            step = [ET.Element("forward"), d, ET.Element("backup")] if ticks > 0 else [d]
            if ticks > 0:
                for el in (step[0], step[2]):
                    ET.SubElement(el, "duration").text = str(ticks)
            added += step
        measure[lead:lead] = added
    return part


def _unfold(part, p: str):
    """The part in played order (repeats and endings unfolded), ties merged."""
    from music21 import bar, stream

    repeats = any(isinstance(b, bar.Repeat) for m in part.getElementsByClass(stream.Measure)
                  for b in (m.leftBarline, m.rightBarline)) or \
        any(part.recurse().getElementsByClass(["RepeatBracket", "RepeatExpression"]))
    if not repeats:  # expandRepeats copies the whole part (seconds for a long one)
        part.stripTies(inPlace=True, matchByPitch=True)
        return part
    try:
        expanded = part.expandRepeats()
    except Exception as exc:  # music21's ExpanderException (unbalanced repeats) and kin
        raise ScoreError(f"the repeats cannot be unfolded ({sanitise_line(exc)}); check the repeat barlines and "
                         "endings", path=p) from None
    expanded.stripTies(inPlace=True, matchByPitch=True)  # a copy: expandRepeats made one (seconds for a long part)
    return expanded


def _line(played, chords: str, tempo_scale: float, limits: ScoreLimits, p: str,
          diags: list[Diagnostic]) -> tuple[tuple[ScoreNote, ...], tuple[TempoChange, ...], tuple[TimeSignature, ...]]:
    """Notes with their times (tempo map, fermatas), bars and beats, in played order."""
    from music21 import stream

    events = []  # (offset_q, beat, measure, element)
    tempos: list[tuple[float, float]] = []
    sigs: list[TimeSignature] = []
    beat_q = 1.0  # the time signature's beat [quarter notes]
    for m in played.getElementsByClass(stream.Measure):
        m_off, pad = float(m.offset), float(m.paddingLeft or 0.0)  # a pickup's missing beats
        for in_m, el in _in_measure(m):
            off = m_off + in_m
            if "MetronomeMark" in el.classSet:
                bpm = el.getQuarterBPM()
                if bpm is not None and math.isfinite(bpm) and bpm > 0:
                    tempos.append((off, float(bpm)))
            elif "TimeSignature" in el.classSet:
                beat_q = 4.0 / el.denominator
                if not sigs or (sigs[-1].numerator, sigs[-1].denominator) != (el.numerator, el.denominator):
                    sigs.append(TimeSignature(off, el.numerator, el.denominator))
            elif "GeneralNote" in el.classSet:
                events.append((off, 1.0 + (in_m + pad) / beat_q, m, el))
    events.sort(key=lambda e: e[0])
    tempos = sorted({round(o, 9): (o, b) for o, b in sorted(tempos)}.values())  # the last mark at an offset wins
    if not tempos or tempos[0][0] > _EPS:
        tempos.insert(0, (0.0, DEFAULT_QUARTER_BPM))
    tempos = [t for i, t in enumerate(tempos) if i == 0 or t[1] != tempos[i - 1][1]]
    clock = _Clock(tuple(o for o, _ in tempos), tuple(b for _, b in tempos))
    fermata_extra_s = 0.0  # score time fermatas have added so far
    raw: list[tuple] = []  # onset_s, duration_s, onset_q, dur_q, beat, measure, element
    for off, beat, m, el in events:
        ql = float(el.quarterLength)
        if el.duration.isGrace:
            if not el.isRest:
                diags.append(Diagnostic(Level.WARNING, "grace-dropped",
                                        f"grace note {note_name(_kept_pitch([q.midi for q in el.pitches], chords))} "
                                        "is not played (cellocc plays grace notes not yet)",
                                        Where(bar=m.number, beat=beat)))
            continue
        if ql <= 0:
            continue
        onset_s = clock.seconds(off) + fermata_extra_s
        dur_s = clock.seconds(off + ql) - clock.seconds(off)
        written = el.editorial.get("cellocc") if "cellocc" in el.editorial else None
        if written.fermata if written is not None else _has_fermata(el):
            fermata_extra_s += (limits.fermata_factor - 1.0) * dur_s
            dur_s *= limits.fermata_factor
        if not el.isRest:
            raw.append((onset_s, dur_s, off, ql, beat, m, el))
    if not raw:
        raise ScoreError("the part has no notes of non-zero length", path=p)
    if len(raw) > limits.max_notes:  # repeats unfolded
        over = raw[limits.max_notes]
        raise ScoreError(f"the part plays {len(raw)} notes with its repeats, more than the rig's score_limits.max_notes "
                         f"({limits.max_notes}); this is note {limits.max_notes}: split the score, or raise the limit "
                         "in the rig file", path=p, where=Where(note=limits.max_notes, bar=over[5].number, beat=over[4]))
    origin_s = raw[0][0]
    notes: list[ScoreNote] = []
    prev_src: int | None = None
    prev_sid: int | None = None
    next_sid = 0
    for onset_s, dur_s, off, ql, beat, m, el in raw:
        k = len(notes)
        onset = (onset_s - origin_s) / tempo_scale
        duration = dur_s / tempo_scale
        where = Where(note=k, bar=m.number, beat=beat, time_s=onset)
        pitches = [q.midi for q in el.pitches]
        pitch = _kept_pitch(pitches, chords)
        if el.isChord and len(set(pitches)) > 1 and chords != "double":
            diags.append(Diagnostic(Level.INFO, "chord-reduced",
                                    f"chord {', '.join(note_name(q) for q in sorted(pitches))}: kept "
                                    f"{note_name(pitch)} (--chords {chords})", where))
        if duration > limits.max_note_s:
            raise ScoreError(f"{note_name(pitch)} lasts {duration:.6g} s, longer than the rig's score_limits.max_note_s "
                             f"({limits.max_note_s:g} s); shorten it or raise the limit in the rig file",
                             path=p, where=where)
        if onset + duration > limits.max_program_s:
            raise ScoreError(f"{note_name(pitch)} ends {onset + duration:.6g} s into the score, past the rig's "
                             f"score_limits.max_program_s ({limits.max_program_s:g} s); split the score, or raise "
                             "the limit in the rig file", path=p, where=where)
        written: _Written | None = el.editorial.get("cellocc") if "cellocc" in el.editorial else None
        dynamic = written.dynamic if written else DEFAULT_DYNAMIC
        arts = _articulations(el, written)
        bow = _bow_mark(el, where, diags)
        hairpin = Hairpin(written.hairpin[0], *(min(8.0, max(1.0, x)) for x in written.hairpin[1:])) \
            if written and written.hairpin else None
        # slur ids in played order: a repeated slur is a new group, and so is a slur met again at its first note
        src = written.slur if written is not None else None
        if src is None:
            sid = None
        elif src == prev_src and not written.slur_first:
            sid = prev_sid
        else:
            sid, next_sid = next_sid, next_sid + 1
        prev_src, prev_sid = src, sid
        fermata = written.fermata if written is not None else _has_fermata(el)
        parts = (chord_parts(pitches, duration, p, where) if el.isChord and len(set(pitches)) > 1
                 and chords == "double" else (ChordPart(pitch, None, 0.0, 1.0),))
        if len(parts) > 1 and sid is None:  # a broken chord is one bow
            sid, next_sid = next_sid, next_sid + 1
            prev_src, prev_sid = None, None
        for j, pt in enumerate(parts):  # a broken chord's parts keep its bar and beat (the chord's place)
            notes.append(ScoreNote(index=len(notes), pitch=pt.pitch, velocity=dynamic.velocity,
                                   onset_s=ScoreSeconds(onset + pt.start_fraction * duration),
                                   duration_s=pt.fraction * duration, onset_beats=off + pt.start_fraction * ql,
                                   duration_beats=pt.fraction * ql, bar=m.number, beat=beat, dynamic=dynamic,
                                   bow=bow if j == 0 else None, slur=sid, articulations=arts, hairpin=hairpin,
                                   fermata=fermata, double_stop_pitch=pt.double_stop_pitch))
    notes = _single_note_slurs_dropped(notes)
    for a, b in zip(notes, notes[1:]):
        if b.onset_s < a.end_s - 1e-9:
            raise ScoreError(f"{b.name} starts before {a.name} ends: the part is not one line", path=p, where=b.where)
    tempo_map = tuple(TempoChange(o, b) for o, b in tempos)
    return tuple(notes), tempo_map, tuple(sigs) or (TimeSignature(0.0, 4, 4),)


def _in_measure(m):
    """(offset in the measure [quarter notes], element) of a measure and of its voices."""
    for el in m:
        if "Voice" in el.classSet:
            v_off = float(el.offset)
            yield from ((v_off + float(e.offset), e) for e in el)
        else:
            yield float(el.offset), el


def _single_note_slurs_dropped(notes: list[ScoreNote]) -> list[ScoreNote]:
    """A slur over one note (a tie merged into it) is no slur; ids renumbered from 0 in order."""
    from dataclasses import replace

    sizes: dict[int, int] = {}
    for sid in (n.slur for n in notes):
        if sid is not None:
            sizes[sid] = sizes.get(sid, 0) + 1
    renum: dict[int, int] = {}
    out = []
    for n in notes:
        sid = n.slur if n.slur is not None and sizes[n.slur] >= 2 else None
        if sid is not None:
            sid = renum.setdefault(sid, len(renum))
        out.append(replace(n, slur=sid) if sid != n.slur else n)
    return out


def _articulations(el, written: _Written | None) -> tuple[Articulation, ...]:
    seen: list[Articulation] = []
    for a in el.articulations:
        art = _ARTICULATIONS.get(type(a).__name__)
        if art is not None and art not in seen:
            seen.append(art)
    # staccato under a slur is portato (louré): the notes are parted inside one bow
    if written is not None and written.slur is not None and Articulation.STACCATO in seen:
        seen[seen.index(Articulation.STACCATO)] = Articulation.PORTATO
    return tuple(dict.fromkeys(seen))


def _bow_mark(el, where: Where, diags: list[Diagnostic]) -> Bow | None:
    marks = {Bow.UP if type(a).__name__ == "UpBow" else Bow.DOWN
             for a in el.articulations if type(a).__name__ in ("UpBow", "DownBow")}
    if len(marks) > 1:
        diags.append(Diagnostic(Level.WARNING, "bow-marks-conflict",
                                "the note has both an up-bow and a down-bow mark: neither is kept", where))
        return None
    return next(iter(marks), None)


class _Clock:
    """Piecewise-constant tempo: quarter-note offset -> seconds, from each change's exact start."""

    def __init__(self, offsets_q: tuple[float, ...], quarter_bpm: tuple[float, ...]) -> None:
        self.offsets_q, self.quarter_bpm = offsets_q, quarter_bpm  # the first offset is 0
        self.start_s = [0.0]
        for i in range(1, len(offsets_q)):
            self.start_s.append(self.start_s[-1] + (offsets_q[i] - offsets_q[i - 1]) * 60.0 / quarter_bpm[i - 1])

    def seconds(self, off: float) -> float:
        i = max(0, bisect.bisect_right(self.offsets_q, off) - 1)
        return self.start_s[i] + (off - self.offsets_q[i]) * 60.0 / self.quarter_bpm[i]
