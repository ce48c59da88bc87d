"""The docs teach what the code does (issue 16): every public function of
foldwing_core has numpydoc sections and a runnable ``Examples`` block, run here
as doctests, and the README's "Library in five lines" prints what it says."""
import contextlib
import doctest
import inspect
import io
import pathlib
import pkgutil
import re

import pytest

import foldwing_core

ROOT = pathlib.Path(__file__).resolve().parents[2]
#: the public functions and classes (modules and constants have no Examples)
PUBLIC = [n for n in foldwing_core.__all__
          if inspect.isfunction(getattr(foldwing_core, n))
          or inspect.isclass(getattr(foldwing_core, n))]
FUNCTIONS = [n for n in PUBLIC if inspect.isfunction(getattr(foldwing_core, n))]
MODULES = sorted(m.name for m in pkgutil.iter_modules(foldwing_core.__path__)
                 if m.name != "__main__")


@pytest.mark.parametrize("name", FUNCTIONS)
def test_every_public_function_has_numpydoc_sections(name):
    doc = inspect.getdoc(getattr(foldwing_core, name)) or ""
    for section in ("Parameters", "Returns", "Examples"):
        assert re.search(rf"^{section}\n-{{{len(section)}}}$", doc, re.M), section
    assert ">>> " in doc.split("Examples\n--------")[1]


def _doctests():
    """Every doctest in the package: the modules' own, and those of the public
    names (a decorated function is found by its name here, not by its module);
    one per docstring."""
    finder = doctest.DocTestFinder()
    tests = {}
    for name in MODULES:
        mod = __import__(f"foldwing_core.{name}", fromlist=[name])
        for t in finder.find(mod):
            tests[t.docstring] = t
    for name in PUBLIC:
        obj = getattr(foldwing_core, name)
        for t in finder.find(obj, f"foldwing_core.{name}", globs={}):
            tests.setdefault(t.docstring, t)
    return sorted((t for t in tests.values() if t.examples), key=lambda t: t.name)


DOCTESTS = _doctests()


def test_every_public_function_has_an_example_that_runs():
    named = {t.name.split(".")[-1] for t in DOCTESTS}
    assert set(FUNCTIONS) | {"AeroModel"} <= named


@pytest.mark.parametrize("test", DOCTESTS, ids=lambda t: t.name)
def test_docstring_examples(test):
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    out = io.StringIO()
    result = runner.run(test, out=out.write)
    assert result.failed == 0, out.getvalue()


def _readme_block(after: str, lang: str) -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    tail = text[text.index(after):]
    m = re.search(rf"```{lang}\n(.*?)```", tail, re.S)
    return m.group(1)


def test_readme_library_example_prints_what_the_readme_says():
    code = _readme_block("## Library in five lines", "python")
    expected = _readme_block("This prints:", "")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(code, "README.md", "exec"), {})
    got = buf.getvalue()
    # exactly as printed, but for epsilon: round-off (the README's 5.5e-15), only its size
    eps = re.compile(r"epsilon = (\S+),")
    assert eps.sub("epsilon = ?,", got) == eps.sub("epsilon = ?,", expected)
    assert float(eps.search(got).group(1)) < 1e-12
