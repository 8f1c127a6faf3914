"""The README and the book read as documents: the README is a guide of at most 200 lines; every
relative link in the README, the book's pages and the top-level guides leads to a file of the
repository, and every `#anchor` to a heading of its page (GitHub's and mdBook's ids alike); every
page of docs/SUMMARY.md exists and every Markdown page of the book is in it; no link leaves the
repository by a relative path, nor a book page the book's folder (the rendered book has only docs/). (`mdbook build docs` itself runs in .ci/run.)"""

from __future__ import annotations

import re
from pathlib import Path

from conftest import ROOT

DOCS = ROOT / "docs"
TOP = [ROOT / n for n in ("README.md", "ARCHITECTURE.md", "CONTRIBUTING.md", "CHANGELOG.md")]


def summary_pages() -> list[Path]:
    return [DOCS / p for p in re.findall(r"\]\(([^)#]+\.md)\)", (DOCS / "SUMMARY.md").read_text())]


def prose(text: str) -> str:
    """The text outside fenced code blocks and inline code."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def slug(heading: str) -> str:
    """The id GitHub and mdBook give a heading."""
    s = re.sub(r"`|\*|\[|\]\([^)]*\)", "", heading).strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    heads = re.findall(r"^#{1,6} (.+)$", re.sub(r"^```.*?^```", "", page.read_text(), flags=re.S | re.M), re.M)
    return {slug(h) for h in heads}


def links_in(text: str) -> list[str]:
    return re.findall(r"\]\(([^)\s]+)\)", prose(text))


def links(page: Path) -> list[str]:
    return links_in(page.read_text())


def test_the_readme_is_a_short_guide():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200, len(lines)
    for part in ("## Quick start", "## Tests", "## Documentation", "## Licence and citation", "## Requirements"):
        assert part in lines, part


def test_every_page_is_in_the_summary_and_every_summary_entry_exists():
    listed = summary_pages()
    assert all(p.exists() for p in listed), [p for p in listed if not p.exists()]
    book = {p for p in DOCS.rglob("*.md") if p.name != "SUMMARY.md"}
    # Reports a campaign writes beside its data are results' data, not pages.
    data = {p for p in book if p.name == "report.md"}
    assert book - data <= set(listed), sorted(str(p.relative_to(DOCS)) for p in book - data - set(listed))


def test_every_relative_link_and_anchor_resolves_inside_the_repository():
    broken, book = [], set(summary_pages())
    for page in TOP + summary_pages():
        for target in links(page):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("<"):
                continue  # an absolute URL
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if ROOT.resolve() not in dest.parents and dest != ROOT.resolve():
                broken.append((page.name, target, "outside the repository"))
            elif page in book and DOCS.resolve() not in dest.parents:
                broken.append((page.name, target, "outside docs/: the rendered book has no such file"))
            elif not dest.exists():
                broken.append((page.name, target, "no such file"))
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                broken.append((page.name, target, "no such heading"))
    assert not broken, broken


def test_the_quick_start_is_one_text_in_the_readme_and_the_book():
    readme = (ROOT / "README.md").read_text()
    assert readme.count("<!-- ANCHOR: quickstart -->") == 1 and readme.count("<!-- ANCHOR_END: quickstart -->") == 1
    assert "{{#include ../../README.md:quickstart}}" in (DOCS / "guide" / "getting-started.md").read_text()
    # The book renders the part at docs/guide/, so a relative link in it would lead elsewhere there.
    part = readme[readme.index("<!-- ANCHOR: quickstart -->"):readme.index("<!-- ANCHOR_END: quickstart -->")]
    assert not [t for t in links_in(part) if not re.match(r"^[a-z][a-z0-9+.-]*:", t)], "a relative link in the quick start"


STATUS = {"BAD_REQUEST": 400, "UNAUTHORIZED": 401, "NOT_FOUND": 404, "METHOD_NOT_ALLOWED": 405, "CONFLICT": 409,
          "PAYLOAD_TOO_LARGE": 413, "UNSUPPORTED_MEDIA_TYPE": 415, "UNPROCESSABLE_ENTITY": 422,
          "INTERNAL_SERVER_ERROR": 500, "SERVICE_UNAVAILABLE": 503}


def test_the_problem_types_table_is_the_servers():
    code = "\n".join(p.read_text() for p in (ROOT / "server" / "src").rglob("*.rs"))
    made = {(slug, STATUS[status], title) for status, slug, title in
            re.findall(r'(?:ApiError|Self)::new\(\s*StatusCode::(\w+),\s*"([a-z-]+)",\s*"([^"]+)"', code)}
    page = (DOCS / "reference" / "http.md").read_text()
    table = page[page.index("<!-- problem types: begin -->"):page.index("<!-- problem types: end -->")]
    rows = {(slug, int(status), title) for slug, status, title in
            re.findall(r"^\| `([a-z-]+)` \| (\d+) \| ([^|]+?) \|", table, re.M)}
    assert rows == made, (sorted(made - rows), sorted(rows - made))


def test_the_command_line_reference_is_the_binarys_help():
    import subprocess

    from conftest import BINARY

    page = (DOCS / "reference" / "cli.md").read_text()
    blocks = re.findall(r"<!-- help: ([a-z ]*) -->\n```text\n(.*?)\n```", page, re.S)
    assert len(blocks) >= 8, "the binary and each subcommand"
    for args, text in blocks:
        out = subprocess.run([str(BINARY), *args.split(), "--help"], capture_output=True, text=True, check=True)
        assert out.stdout.rstrip("\n") == text, f"`mluas-server {args} --help` differs from docs/reference/cli.md"


def routes_of_the_table(page: str) -> set[tuple[str, str]]:
    """(method, path) of every route the reference's route table names: a cell's `GET /a`, `/b`
    is GET /a and GET /b, `GET /a`, `PUT /a` two methods of one path."""
    table = page[page.index("| route | what it does |"):]
    table = table[:table.index("\n\n")]
    routes = set()
    for cell in re.findall(r"^\| ([^|]+) \|", table, re.M)[1:]:
        method = None
        for item in re.findall(r"`([^`]+)`", cell):
            parts = item.split()
            method, path = (parts[0], parts[1]) if len(parts) == 2 else (method, parts[0])
            routes.add((method.lower(), path.split("?")[0]))
    return routes


def test_the_route_table_is_the_openapi_documents(serve):
    """Every route the server's OpenAPI document declares is in the reference's table, and the table
    names no other; routes a mutating request needs the token for are said to need it."""
    doc = serve().client.get("/api/v1/openapi.json").json()
    declared = {(method, path) for path, ops in doc["paths"].items() for method in ops}
    page = (DOCS / "reference" / "http.md").read_text()
    listed = routes_of_the_table(page)
    assert listed == declared, (sorted(declared - listed), sorted(listed - declared))
    guarded = {(m, p) for p, ops in doc["paths"].items() for m, op in ops.items()
               if {"bearer": []} in op.get("security", [])}
    assert guarded == {(m, p) for m, p in declared if m != "get"}, "every mutating route, and only those"
