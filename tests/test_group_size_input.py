"""Group-size bad input (one line, exit 2, nothing written): a validation group too small
for the CP's neighbour slots, a fixed graph giving the target more neighbours than the
CP's slots, an unknown VT in --members."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize(("args", "match"), [
    (("--members", "5,4"), "at least 4 players"),
    (("--members", "5,6,4", "--mode", "closed_loop"), "this group has 3"),
    (("--preset", "all", "--topology", "complete"), "use max_neighbours >= 6"),
    (("--members", "5,6,VT8,4"), "unknown virtual trainer 'VT8'"),
])  # fmt: skip
def test_validate_refuses_groups_that_do_not_fit_the_cp(cli, tmp_path, args, match) -> None:
    out = tmp_path / "out"
    r = cli("validate", *args, "--trials", "2", "--duration", "10", "--out", out)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and match in lines[0], r.stderr
    assert not out.exists()
