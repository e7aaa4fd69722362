"""Every Python snippet of the README and of the docs it points to runs as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
#: The pages whose ```python blocks must run (docs/cli.md: from docs/cli-notes/).
PAGES = (README, ROOT / "docs" / "python.md", ROOT / "docs" / "cli.md")


def _blocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(encoding="utf-8"), flags=re.S)


BLOCKS = [(page, code) for page in PAGES for code in _blocks(page)]


def test_the_readme_has_a_python_snippet() -> None:
    assert _blocks(README), "no ```python block in README.md"


def test_the_readme_is_short() -> None:
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 300, f"README.md has {len(lines)} lines; the details go to docs/"


@pytest.mark.parametrize(
    "page, code",
    BLOCKS,
    ids=[f"{page.relative_to(ROOT)}-{i}" for i, (page, _) in enumerate(BLOCKS)],
)
def test_snippet_runs(
    page: Path, code: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    exec(compile(code, str(page), "exec"), namespace)
    # The snippets that simulate, state the shapes in their comments; check them.
    if "res" in namespace:
        assert namespace["res"].x.shape == (4, 4, 510)  # type: ignore[attr-defined]
    if page == README and "out" in namespace:  # the validation snippet's p value
        assert 0.0 <= namespace["out"].summary["rms"]["p"] <= 1.0  # type: ignore[attr-defined]
    # The quickstart's table: one row per sample and player.
    if page == README and "traj" in namespace:
        assert len(namespace["traj"]) == 2 * 510 * 4  # type: ignore[arg-type]
        assert namespace["x"].shape == (2 * 510, 4)  # type: ignore[attr-defined]
