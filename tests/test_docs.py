"""The README and docs/: a front page a newcomer reads in minutes, links that resolve,
and the results table's commands that run."""

from __future__ import annotations

import re
import shlex

import pytest
from conftest import ROOT, run_cli

README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _anchors(path) -> set[str]:
    """GitHub's anchors of a Markdown file's headings."""
    out = set()
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            out.add(re.sub(r"[^a-z0-9 _-]", "", title).replace(" ", "-"))
    return out


def test_the_readme_is_a_front_page():
    words = len(README.read_text().split())
    assert words <= 1500, f"README.md has {words} words (at most ~1,500: the rest in docs/)"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_relative_links_resolve(page):
    for target in LINK.findall(page.read_text()):
        if re.match(r"[a-z]+://", target) or target.startswith("mailto:"):
            continue
        file, _, anchor = target.partition("#")
        path = (page.parent / file).resolve() if file else page
        assert path.exists(), f"{page.name}: broken link {target}"
        if anchor and path.suffix == ".md":
            assert anchor in _anchors(path), f"{page.name}: no heading for #{anchor} in {file}"


def _results_commands() -> list[str]:
    text = README.read_text()
    table = text[text.index("## Results against the paper") :]
    table = table[: table.index("\n## ", 5)]
    cmds = re.findall(r"`(toro-balance run [^`]+)`", table)
    return list(dict.fromkeys(cmds))


def test_the_results_table_quotes_runnable_commands():
    assert len(_results_commands()) >= 6


@pytest.mark.parametrize("command", _results_commands())
def test_a_results_command_runs(command):
    """Each command of the README's results table, for 0.3 s of simulated time."""
    args = shlex.split(command)[1:] + ["--duration", "0.3"]
    p = run_cli(*args)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "fell                          no" in p.stdout


def test_the_schema_page_is_generated_from_the_code():
    """docs/schema.md is ``python -m toro_balance.docs_schema``'s output: every key of
    the Scenario dataclasses with its type and default."""
    from toro_balance.docs_schema import table

    assert (ROOT / "docs" / "schema.md").read_text() == table()
    assert "| `controller.balancer.end_effectors[].K` | list[float] |" in table()
