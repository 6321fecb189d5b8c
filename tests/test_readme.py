"""The README's Python snippets run as written (and the two set-up commands are what CI uses).

A snippet for an optional client (the "Use it with" section) is preceded by a marker line,
``<!-- readme-test: needs MODULE [MODULE ...] (how to install) -->``: it runs where every named module
imports and is skipped otherwise, with the install hint as the reason, so the suite stays green on a
fresh machine that installs only ``.[rl,tune,test]``. Unmarked snippets always run.
"""

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")

#: An optional marker line, then a python block.
BLOCK_RE = re.compile(r"(?:<!-- readme-test: needs (?P<needs>[\w. ]+?) \((?P<hint>[^\n]*)\) -->\n)?```python\n(?P<code>.*?)```",
                      flags=re.S)
#: A print's claimed output: ``print(...)  # prints <the line printed>; <comment>``.
PRINTS_RE = re.compile(r"print\(.*#\s*prints (?P<claim>[^;\n]+)")
#: (modules the block needs, install hint, code), in README order.
BLOCKS = [(tuple(m["needs"].split()) if m["needs"] else (), m["hint"] or "", m["code"]) for m in BLOCK_RE.finditer(README)]


def test_readme_has_snippets_and_commands():
    assert len(BLOCKS) >= 2
    assert len(BLOCKS) == README.count("```python\n")
    assert README.count("<!-- readme-test:") == sum(bool(needs) for needs, _, _ in BLOCKS), \
        "a readme-test marker that is not of the form '<!-- readme-test: needs MODULE (hint) -->' right above a python block"
    assert "make demo" in README and "make test" in README
    assert "make test" in (ROOT / ".ci" / "run").read_text()


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_snippet_runs(index, capsys):
    needs, hint, code = BLOCKS[index]
    for module in needs:
        pytest.importorskip(module, reason=f"README python block {index} needs {module}: {hint}")
    namespace: dict = {}
    exec(compile(code, f"README.md[python block {index}]", "exec"), namespace)
    printed = capsys.readouterr().out
    assert printed.strip(), "each README snippet prints its result"
    for claim in PRINTS_RE.findall(code):  # "# prints X; ..." after a print: X is one of the lines printed
        assert claim.strip() in printed.splitlines(), f"README python block {index} claims it prints {claim!r}:\n{printed}"
