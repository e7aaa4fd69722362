"""Size limits of the source: no function over 80 lines of code, no module over 600.

Lines of code exclude blank lines, comments and docstrings.
"""

from __future__ import annotations

import ast
import io
import tokenize
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src" / "cyberplayer"
MAX_FUNCTION, MAX_MODULE = 80, 600
_SKIP = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
         tokenize.ENDMARKER}  # fmt: skip


def _code_lines(text: str) -> tuple[set[int], ast.Module]:
    tree = ast.parse(text)
    docs: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef | ast.Module):
            first = node.body[0] if node.body else None
            if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)):  # fmt: skip
                docs.update(range(first.lineno, (first.end_lineno or first.lineno) + 1))
    lines: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type not in _SKIP:
            lines.update(range(tok.start[0], tok.end[0] + 1))
    return lines - docs, tree


def test_a_counter_of_code_lines_that_knows_docstrings() -> None:
    lines, _ = _code_lines('def f():\n    """Doc.\n\n    More."""\n    # note\n\n    return 1\n')
    assert sorted(lines) == [1, 7]


def test_no_function_or_module_over_the_limits() -> None:
    over = []
    for path in sorted(SRC.rglob("*.py")):
        lines, tree = _code_lines(path.read_text(encoding="utf-8"))
        if len(lines) > MAX_MODULE:
            over.append(f"{path.relative_to(SRC)}: {len(lines)} lines")
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = sum(node.lineno <= k <= (node.end_lineno or node.lineno) for k in lines)
                if n > MAX_FUNCTION:
                    over.append(f"{path.relative_to(SRC)}:{node.lineno} {node.name}: {n} lines")
    assert not over, "\n".join(over)
