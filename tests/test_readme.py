"""Issue 40 item 7 (in part): the README points only inside the repository, and what it links
to exists."""

from __future__ import annotations

import re

from helpers import ROOT


def test_the_readme_does_not_point_outside_the_repository():
    text = (ROOT / "README.md").read_text()
    outside = re.findall(r"(?<![\w.])\.\./[^\s`)]+", text)
    assert not outside, outside
    for target in re.findall(r"\]\(([^)#\s]+)\)", text):
        if not re.match(r"[a-z]+://", target):
            assert (ROOT / target).exists(), target
