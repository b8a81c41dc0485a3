"""The C reference sender printed in docs/serial-protocol.md, compiled and checked against the vectors.

A firmware author copies that C; this test makes sure it produces exactly the
bytes of the document's test vectors (and the same COBS as our encoder at the
254-byte block edges).  It needs a C compiler, which this machine has; where
there is none the test reports a skip rather than pretending to pass.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest
from test_framing import DOC, VECTORS

from arcball_hid.framing import cobs_encode

CC = shutil.which("gcc") or shutil.which("cc")


def c_literal(data: bytes) -> str:
    return "{" + ", ".join(f"0x{b:02x}" for b in data) + "}" if data else "{0}"


@pytest.fixture(scope="module")
def c_program(tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler")
    (reference,) = re.findall(r"```c\n(.*?)```", DOC.read_text(), re.S)
    cobs_cases = [bytes(range(1, 255)), bytes(range(1, 255)) + b"\x00", b"\x11" * 253, b"\x22" * 255,
                  b"\x00" * 3, b"", b"\x01\x00" * 200 + b"\x33" * 300]
    lines = ["#include <stdio.h>", reference,
             "static void hex(const uint8_t *p, size_t n)",
             "{ for (size_t i = 0; i < n; i++) printf(\"%02x\", p[i]); printf(\"\\n\"); }",
             "int main(void) {", "    uint8_t wire[1200], body[300];", "    size_t len;"]
    for v in VECTORS:
        lines.append(f"    arcball_tx_seq = {v['seq']}u;")
        if v["type"] == "HELLO":
            desc = bytes.fromhex(v["descriptor"])
            lines += [f"    {{ static const uint8_t desc[] = {c_literal(desc)};",
                      f"      len = arcball_hello_body({v['vendor_id']}, {v['product_id']}, "
                      f"\"{v['device_name']}\", desc, {len(desc)}, body); }}"]
        else:
            raw = bytes.fromhex(v["body"])
            lines += [f"    {{ static const uint8_t b[] = {c_literal(raw)};",
                      f"      memcpy(body, b, {len(raw)}); len = {len(raw)}; }}"]
        lines.append(f"    hex(wire, arcball_frame({v['type']}, {v['t_us']}u, body, len, wire));")
    for i, case in enumerate(cobs_cases):
        lines += [f"    {{ static const uint8_t in{i}[] = {c_literal(case)};",
                  f"      hex(wire, arcball_cobs(in{i}, {len(case)}, wire)); }}"]
    lines += ["    return 0;", "}"]
    workdir = tmp_path_factory.mktemp("cref")
    source, binary = workdir / "ref.c", workdir / "ref"
    source.write_text("\n".join(lines) + "\n")
    subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O1", "-o", str(binary), str(source)],
                   check=True, capture_output=True, text=True)
    output = subprocess.run([str(binary)], check=True, capture_output=True, text=True).stdout.split()
    return output[: len(VECTORS)], list(zip(cobs_cases, output[len(VECTORS):], strict=True))


@pytest.mark.parametrize("index", range(len(VECTORS)), ids=[v["name"] for v in VECTORS])
def test_c_reference_sends_the_vector_bytes(c_program, index):
    frames, _ = c_program
    assert bytes.fromhex(frames[index]) == bytes.fromhex(VECTORS[index]["wire"])


def test_c_reference_cobs_matches_ours_at_block_edges(c_program):
    _, cobs_results = c_program
    for data, printed in cobs_results:
        assert bytes.fromhex(printed) == cobs_encode(data), data[:8]
