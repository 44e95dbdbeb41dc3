"""The code and the links of README.md (and of docs/USAGE.md, the guide it points to) work as written.

Each ```python block runs as it stands, in a fresh namespace (they are short: one episode of each view, a small
batched core); a relative link must name a file of the repository, and its #anchor a heading of that file.
"""

from __future__ import annotations

import re
import textwrap
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GUIDES = ("README.md", "docs/USAGE.md")
_BLOCK = re.compile(r"^( *)```python\n(.*?)^\1```", re.M | re.S)
_LINK = re.compile(r"\]\(([^)\s]+)\)")


def python_blocks(text: str) -> list[str]:
    """The ```python blocks of a Markdown text, dedented (a block inside a list item is indented)."""
    return [textwrap.dedent(body) for _, body in _BLOCK.findall(text)]


def heading_anchor(heading: str) -> str:
    """The anchor Python-Markdown's toc extension (mkdocs) gives a heading: markup dropped, lower case, words joined
    by hyphens."""
    text = re.sub(r"[`*_]", "", heading)
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode()
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def _blocks() -> list[pytest.param]:
    params = []
    for guide in GUIDES:
        for i, block in enumerate(python_blocks((ROOT / guide).read_text())):
            params.append(pytest.param(block, id=f"{guide}[{i}]"))
    return params


def test_the_extraction_finds_every_block():
    text = "a\n\n```python\nx = 1\n```\n\n- item\n\n  ```python\n  y = 2\n  ```\n\n```\nnot python\n```\n"
    assert python_blocks(text) == ["x = 1\n", "y = 2\n"]
    assert len(python_blocks((ROOT / "README.md").read_text())) >= 2  # a loop on each view


def test_the_anchors_are_mkdocs_own():
    assert (
        heading_anchor("Closing the learner's gap: the ablation study")
        == "closing-the-learners-gap-the-ablation-study"
    )
    assert heading_anchor("8. Metrics and the oracle's bounds") == "8-metrics-and-the-oracles-bounds"
    assert heading_anchor("`skylane bench`") == "skylane-bench"


@pytest.mark.parametrize("block", _blocks())
def test_python_block_runs(block, monkeypatch, tmp_path):
    if "ray.rllib" in block:
        pytest.importorskip("ray.rllib")
    if "skylane.integrations" in block:  # the [marl] extra
        pytest.importorskip("benchmarl")
    monkeypatch.chdir(tmp_path)  # whatever a block writes stays out of the repository
    exec(compile(block, "<guide>", "exec"), {"__name__": "__guide__"})


@pytest.mark.parametrize("guide", GUIDES)
def test_relative_links_resolve(guide):
    source = ROOT / guide
    checked = 0
    for target in _LINK.findall(source.read_text()):
        if re.match(r"[a-z]+:", target):  # https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        file = (source.parent / path).resolve() if path else source
        assert file.is_file(), f"{guide}: link to {target}: no file {file}"
        if anchor:
            headings = re.findall(r"^#+ (.*)$", file.read_text(), re.M)
            assert anchor in {heading_anchor(h) for h in headings}, (
                f"{guide}: link to {target}: no such heading"
            )
        checked += 1
    assert checked > 0
