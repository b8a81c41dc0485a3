"""Malformed output URLs are OutputErrors that quote the grammar, never a bare ValueError.

Found by bench/fuzz.py (target ``output_url``): ``urlsplit`` raises ValueError
for a bad bracketed host (``[]``, ``[::1``, ``[8:1]``), and it escaped both
``open_output`` and ``Output``'s own URL parsing.
"""

from __future__ import annotations

import pytest

from arcball_hid.errors import OutputError
from arcball_hid.outputs import open_output
from arcball_hid.outputs.base import Output

BAD = ["osc://[]:9000/x", "osc://[::1:9000/x", "osc://[8:1]:9000", "osc://[:1]/"]


class Probe(Output):
    """The smallest real Output: its URL parsing is the base class's (nothing is ever started)."""

    SCHEME = "osc"
    GRAMMAR = "osc://HOST:PORT[/PREFIX]"

    async def _open(self) -> None:
        raise OutputError("not started in this test")

    async def _send(self, orientations) -> None:
        raise OutputError("not started in this test")

    async def _close(self) -> None:
        return None


@pytest.mark.parametrize("url", BAD)
def test_open_output_rejects_a_bad_host_with_an_output_error(url):
    with pytest.raises(OutputError, match="URL"):
        open_output(url)


@pytest.mark.parametrize("url", BAD)
def test_the_base_parser_rejects_a_bad_host_quoting_the_grammar(url):
    with pytest.raises(OutputError, match="expected osc://HOST:PORT"):
        Probe(url)
