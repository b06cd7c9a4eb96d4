"""Cuts the excerpts in this folder from OpenScore String Quartets (CC0 1.0; https://github.com/OpenScore/StringQuartets):
the first measures of every part, copied from the score's MusicXML as they are (the measures' XML elements
unchanged, the part list and header kept), so `--part` chooses the cello among the four parts.

    .venv/bin/python scores/openscore/excerpt.py PATH/TO/StringQuartets   # a checkout at SOURCE_COMMIT
"""
from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCE_COMMIT = "2c723a5b7b4ea5420826116dfa912956c6a022c2"
# output name -> (the .mxl in the OpenScore checkout, the last measure kept)
EXCERPTS = {
    "haydn_op1_no3_adagio.musicxml": ("scores/Haydn,_Joseph/String_Quartet_in_D_major,_Hob.III3,_Op.1_No.3/"
                                      "sq8806746.mxl", 8),
}


def score_xml(mxl: Path) -> bytes:
    with zipfile.ZipFile(mxl) as z:
        root = ET.fromstring(z.read("META-INF/container.xml"))
        full = next(el.get("full-path") for el in root.iter() if el.tag.endswith("rootfile"))
        return z.read(full)


def excerpt(xml: bytes, last_measure: int) -> ET.ElementTree:
    root = ET.fromstring(xml)
    for part in root.findall("part"):
        for i, m in enumerate(part.findall("measure")):
            if i >= last_measure:
                part.remove(m)
    return ET.ElementTree(root)


def main(checkout: Path) -> None:
    for name, (path, last) in EXCERPTS.items():
        tree = excerpt(score_xml(checkout / path), last)
        tree.write(HERE / name, encoding="UTF-8", xml_declaration=True)
        print(f"scores/openscore/{name}: measures 1-{last} of {path}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
