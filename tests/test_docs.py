"""The documentation site builds (``make docs``): Sphinx with autodoc + numpydoc over the
docstrings, MyST for docs/*.md, myst-nb for the tutorials; warnings are errors and every
cross-reference must resolve (``nitpicky``), so a broken reference in a docstring fails
here.  The suite builds with ``nb_execution_mode=off`` (the notebooks render without
outputs): tests/test_tutorials.py runs them through the same kind of kernel, so they
are not executed twice; ``make docs`` executes them for the site.
"""

import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

import pyphia_lite

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
#: modules with nothing to read: the ``python -m`` entry, the source hash, the cffi module
NOT_DOCUMENTED = {"pyphia_lite.__main__", "pyphia_lite._sourcehash", "pyphia_lite._kernels"}


def sphinx(srcdir, outdir, *options):
    cmd = [sys.executable, "-m", "sphinx", "-b", "html", "-W", "--keep-going", "-q",
           "-d", str(outdir / "doctrees"), *options, str(srcdir), str(outdir / "html")]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)


def documented_modules():
    text = "".join(p.read_text() for p in (DOCS / "api").glob("*.rst"))
    return set(re.findall(r"^\.\. automodule:: (\S+)", text, flags=re.M))


def test_every_module_has_its_api_page():
    modules = {m.name for m in pkgutil.walk_packages(pyphia_lite.__path__, "pyphia_lite.")}
    modules.add("pyphia_lite")
    missing = sorted(modules - documented_modules() - NOT_DOCUMENTED)
    assert not missing, f"modules on no page of docs/api/: {missing}"
    assert not documented_modules() - modules, "docs/api/ names a module that does not exist"


@pytest.mark.timeout(600)
def test_the_site_builds_without_a_warning(tmp_path):
    r = sphinx(DOCS, tmp_path, "-D", "nb_execution_mode=off")
    assert r.returncode == 0, (r.stdout + r.stderr)[-6000:]
    html = tmp_path / "html"
    for page in ["index", "design", "api/data", "api/methods", "api/coupling",
                 "api/parallel", "tutorials/01_storage"]:
        assert (html / f"{page}.html").exists(), page
    data = (html / "api" / "data.html").read_text()
    assert 'id="pyphia_lite.data.storage.Storage"' in data   # autodoc found the class
    assert "Parameters" in (html / "api" / "exact.html").read_text()   # numpydoc rendered


def test_a_broken_reference_fails_the_build(tmp_path):
    """The settings of docs/conf.py make an unresolved reference an error: the build
    test above can fail."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "conf.py").write_text(f"exec(open({str(DOCS / 'conf.py')!r}).read())\n")
    (src / "index.rst").write_text("Broken\n======\n\nSee :class:`pyphia_lite.NoSuchClass`.\n")
    r = sphinx(src, tmp_path / "out")
    assert r.returncode != 0
    assert "pyphia_lite.NoSuchClass" in r.stderr and "not found" in r.stderr


#: a Markdown link or image: ``[text](target)`` / ``![alt](target)``
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


@pytest.mark.parametrize("page", ["README.md", *sorted(p.relative_to(ROOT).as_posix()
                                                        for p in DOCS.glob("*.md"))])
def test_every_relative_link_names_a_file_that_exists(page):
    """README.md and the pages of docs/ link the pages, the benchmark tables and the
    pictures by relative paths (as a clone and GitHub show them); the site builds the pages
    alone, so a link to a moved or renamed table fails here rather than nowhere."""
    path = ROOT / page
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)  # not inside code blocks
    targets = [t.split("#", 1)[0] for t in LINK.findall(text)
               if "://" not in t and not t.startswith(("#", "mailto:"))]
    missing = [t for t in targets if t and not (path.parent / t).exists()]
    assert not missing, f"{page} links to files that do not exist: {missing}"
