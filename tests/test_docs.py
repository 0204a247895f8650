"""The docs: the generated scenario reference is current, the README stays short, every
relative link leads to a file, and no weights or run logs live under docs/."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"
#: files a run writes that belong in a run folder or in package data, never under docs/
RUN_FILES = {"model.pt", "checkpoint.pt", "metrics.jsonl"}
#: [text](target) and ![alt](target); the target up to a space or the closing parenthesis
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def _reference_module():
    path = ROOT / "scripts" / "scenario_reference.py"
    spec = importlib.util.spec_from_file_location("scenario_reference", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _pages() -> list[Path]:
    return [README, *sorted(DOCS.rglob("*.md"))]


def _without_code(text: str) -> str:
    """``text`` without fenced code blocks and inline code (links there are examples)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def test_scenario_reference_is_current() -> None:
    module = _reference_module()
    page = module.PAGE
    assert page.is_file(), f"{page.relative_to(ROOT)} is missing: run {module.COMMAND}"
    assert page.read_text(encoding="utf-8") == module.render(), (
        f"{page.relative_to(ROOT)} is stale: run {module.COMMAND}"
    )


def test_scenario_reference_covers_every_section() -> None:
    from fleet.envs.scenario import Scenario

    text = _reference_module().render()
    for name in Scenario.model_fields:
        if name in ("name", "description", "source"):
            continue
        assert f"## `{name}:`" in text, name
    assert "`training.dqn.gamma`" in text
    assert "`rewards.turn`" in text


def test_scenario_reference_check_flags_a_stale_page(tmp_path: Path, capsys) -> None:
    module = _reference_module()
    module.PAGE = tmp_path / "scenario-reference.md"
    module.ROOT = tmp_path
    module.PAGE.write_text("# old\n", encoding="utf-8")
    assert module.main(["--check"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and module.COMMAND in err
    assert module.main([]) == 0
    assert module.main(["--check"]) == 0


def test_readme_is_at_most_300_lines() -> None:
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 300, f"README.md has {len(lines)} lines"


@pytest.mark.parametrize("page", _pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_lead_to_files(page: Path) -> None:
    missing = []
    for target in LINK.findall(_without_code(page.read_text(encoding="utf-8"))):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL, mailto:, or an anchor in the same page
        path = target.split("#", 1)[0]
        if not (page.parent / path).exists():
            missing.append(target)
    assert not missing, f"{page.relative_to(ROOT)}: links to missing files: {missing}"


def test_no_weights_or_run_logs_under_docs() -> None:
    found = sorted(str(p.relative_to(ROOT)) for p in DOCS.rglob("*") if p.name in RUN_FILES)
    assert not found, f"run files under docs/ (they belong in a run folder): {found}"


def test_link_pattern_finds_links() -> None:
    text = 'see [a](guide/a.md), ![b](b.png "t") and [c](https://x.org/c) but not `[d](d.md)`'
    assert LINK.findall(_without_code(text)) == ["guide/a.md", "b.png", "https://x.org/c"]
