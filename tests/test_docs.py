"""The API reference builds from the docstrings (pdoc, the ``docs`` extra), and docs/index.md links only to
files that exist."""

import pathlib
import pkgutil
import re
import warnings

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent


def api_modules() -> list[str]:
    """What ``make docs`` documents: mjsoft and every public top-level module and subpackage."""
    import importlib.util

    import mjsoft

    mods = ["mjsoft"] + sorted(f"mjsoft.{m.name}" for m in pkgutil.iter_modules(mjsoft.__path__)
                               if not m.name.startswith("_"))
    if importlib.util.find_spec("gymnasium") is None:       # an optional extra: its page needs it
        mods.remove("mjsoft.gym")
    return mods


@pytest.mark.slow
def test_pdoc_builds_the_package(tmp_path):
    pytest.importorskip("pdoc")
    import pdoc
    import pdoc.render

    pdoc.render.configure(docformat="google", show_source=False)    # the source listings only cost time
    with warnings.catch_warnings():
        warnings.filterwarnings("error", module=r"pdoc(\.|$)")     # pdoc's warnings (a member it cannot read)
        pdoc.pdoc(*api_modules(), output_directory=tmp_path)
    pages = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.html")}
    for page in ("mjsoft.html", "mjsoft/export.html", "mjsoft/model.html", "mjsoft/cli/main.html",
                 "mjsoft/backends/pipeline.html", "mjsoft/navigation.html"):
        assert page in pages
    export_page = (tmp_path / "mjsoft/export.html").read_text()
    assert "full_precision" in export_page and "Menagerie" in export_page


def test_index_links_exist():
    text = (REPO / "docs" / "index.md").read_text()
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text)
    assert len(links) >= 10
    for link in links:
        if "://" in link or link.startswith("api/"):       # the API reference is built by `make docs`
            continue
        assert (REPO / "docs" / link).exists(), link
    for doc in (REPO / "docs").glob("*.md"):                 # every page is reachable from the index
        assert doc.name == "index.md" or doc.name in text, doc.name
    for example in (REPO / "examples").glob("*.py"):
        assert example.name in text, example.name
