"""backends/ never imports navigation, the suite or a command module (read from the source with ast)."""

import ast
import pathlib
import re

from mjsoft.backends import protocol as P

ROOT = pathlib.Path(__file__).resolve().parents[2]
FORBIDDEN = ("mjsoft.navigation", "mjsoft.suite", "mjsoft.cli", "mjsoft.drive_cli")


def _imports(path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module
            yield from (f"{node.module}.{a.name}" for a in node.names)


def test_backends_import_neither_navigation_nor_the_suite():
    files = sorted((ROOT / "mjsoft" / "backends").glob("*.py"))
    assert len(files) >= 8
    bad = [(f.name, m) for f in files for m in _imports(f) if m.startswith(FORBIDDEN)]
    assert not bad


def test_every_frame_in_the_protocol_document_has_a_valid_crc():
    text = (ROOT / "docs" / "protocol.md").read_text()
    kinds = "|".join((*P.HOST_TYPES, *P.DEVICE_TYPES))
    frames = re.findall(rf"\b((?:{kinds}) [0-9][0-9A-Za-z_. -]*\*[0-9A-F]{{4}})\b", text)
    assert len(frames) >= 12
    for line in frames:
        P.parse(line)                     # raises on a wrong checksum


def test_crc_is_the_standard_ccitt_false():
    assert P.crc16(b"123456789") == 0x29B1 and P.crc16(b"") == 0xFFFF
    assert P.crc16(b"SET 17 0 150000 150000 0 0 0") == 0x50AE          # the document's example
