"""Issue 56's goal: docstring and comment lines per code line at most 0.25 over ``jaxthesis/``."""

import ast
import io
import tokenize
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "jaxthesis"
MAX_DENSITY = 0.25
_LAYOUT = (tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER)


def count_lines(source: str) -> tuple[int, int]:
    """(docstring + comment lines, code lines) of one file.

    A docstring line is a line of a module, class or function docstring; a comment line holds
    a comment and no code (a trailing comment leaves its line a code line); a code line is any
    other non-blank line.
    """
    docstring = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            first = node.body[0] if node.body else None
            if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)):
                docstring.update(range(first.lineno, first.end_lineno + 1))
    comment, code = set(), set()
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            comment.add(token.start[0])
        elif token.type not in _LAYOUT:
            code.update(range(token.start[0], token.end[0] + 1))
    code -= docstring
    return len((comment - code) | docstring), len(code)


def test_count_lines_by_hand():
    source = ('"""Module.\n\nMore."""\n\n# why\nx = 1  # trailing\n\n\n'
              'def f():\n    """One."""\n    return x\n')
    # docstrings: 3 + 1 lines; comment-only: 1; code: x = 1, def f, return x.
    assert count_lines(source) == (5, 3)


def test_docstring_and_comment_density():
    files = []
    for path in sorted(PACKAGE.rglob("*.py")):
        words, code = count_lines(path.read_text())
        files.append((words, code, path.relative_to(PACKAGE.parent)))
    words = sum(f[0] for f in files)
    code = sum(f[1] for f in files)
    density = words / code
    # worst offenders: the most lines over the budget of their own code
    worst = sorted(files, key=lambda f: MAX_DENSITY * f[1] - f[0])[:10]
    report = "; ".join(f"{p} {w / max(c, 1):.2f} ({w}/{c})" for w, c, p in worst)
    assert density <= MAX_DENSITY, (
        f"{words} docstring+comment lines / {code} code lines = {density:.3f} > {MAX_DENSITY}; "
        f"worst: {report}")
