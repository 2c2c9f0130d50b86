"""Issue 18: the README as a landing page and the reference pages in docs/.

- Every section of README.md and docs/*.md that states a measured figure (a number with a unit, or a
  band value) names the command that printed it, in a code span or a code block.
- Every relative link resolves to a file (and a heading, for an anchor), and every docs page is linked
  from the README.
- Equation labels appear only as asides to a name in words, and never in the README's prose.
- The README's own-plant example is examples/own_plant.toml and examples/own_plant_report.toml, and
  both load and run.

Each check is a helper that returns what it found wrong; the ``synthetic`` tests show that each one
fails on a page that breaks its rule.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
PAGES = [README, *DOCS]

FENCE = re.compile(r"^```(\w*)\n(.*?)^```\s*$", re.S | re.M)
SPAN = re.compile(r"`([^`\n]+)`")
#: A measured figure: a number with a unit (time, memory, a percentage, a ratio, a band in rad or h
#: units), or a band value in scientific notation with a decimal mantissa (7.655e-04).
FIGURE = re.compile(
    r"(?<![\w.^/-])\d[\d,]*(?:\.\d+)?(?:e[-+]?\d+)?"
    r"(?:\s?(?:µs|us|ms|ns|min|s|MiB|KiB|GiB|MB|kB|GB|B|%|rad/s|rad|h²|h\^2)(?![\w/²^])|x(?![\w²^]))"
    r"|(?<![\w.])\d\.\d+e[-+]\d+")
#: What names a command: make, twist-fmi, a benchmark script, or the venv's programs.
COMMAND = re.compile(r"\bmake [a-z]|\btwist-fmi [a-z-]|\bpython (?:-m )?benchmarks/|\bbenchmarks/bench_\w+\.py"
                     r"|\.venv/bin/")
#: Input blocks: their numbers are values given, not measured.
INPUT_LANGUAGES = ("toml", "python", "ini")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
EQ_LABEL = re.compile(r"\beqs?\. [A-Za-z][\w-]*")


def sections(text: str) -> list[tuple[str, str]]:
    """(heading, body) of every section, a section ending at the next heading of any level."""
    out, heading, body, fenced = [], "(top)", [], False
    for line in text.splitlines(keepends=True):
        if line.startswith("```"):
            fenced = not fenced
        if not fenced and re.match(r"#{1,6} ", line):
            out.append((heading, "".join(body)))
            heading, body = line.strip(), []
        else:
            body.append(line)
    out.append((heading, "".join(body)))
    return out


def prose(body: str) -> str:
    """The body without its fenced code blocks."""
    return FENCE.sub("", body)


def figures(body: str) -> list[str]:
    """The measured figures a section states, outside input blocks (TOML, Python)."""
    text = FENCE.sub(lambda m: "" if m.group(1) in INPUT_LANGUAGES else m.group(2), body)
    return [m.group(0) for m in FIGURE.finditer(text)]


def names_a_command(body: str) -> bool:
    code = [m.group(2) for m in FENCE.finditer(body)] + SPAN.findall(prose(body))
    return any(COMMAND.search(c) for c in code)


def figures_without_command(text: str) -> list[str]:
    """The sections that state a measured figure and name no command, with the figures."""
    return [f"{heading}: {found[:4]}" for heading, body in sections(text)
            if (found := figures(body)) and not names_a_command(body)]


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as hyphens."""
    text = re.sub(r"^#+ ", "", heading.strip()).lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    return {slug(h) for h, _ in sections(path.read_text())[1:]}


def broken_links(page: Path, text: str | None = None) -> list[str]:
    """Relative links of a page whose file, or whose heading, does not exist."""
    text = page.read_text() if text is None else text
    bad = []
    for target in LINK.findall(SPAN.sub("", prose(text))):
        if re.match(r"[a-z]+:", target):   # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{target}: no such heading in {dest.name}")
    return bad


def linked_pages(page: Path) -> set[Path]:
    return {(page.parent / t.partition("#")[0]).resolve() for t in LINK.findall(prose(page.read_text()))
            if not re.match(r"[a-z]+:", t) and t.partition("#")[0]}


def bare_equation_labels(text: str) -> list[str]:
    """Equation labels in prose that are not an aside in parentheses (the name in words beside them)."""
    bad = []
    for para in re.split(r"\n\s*\n", SPAN.sub("``", prose(text))):
        for m in EQ_LABEL.finditer(para):
            before = para[:m.start()]
            if before.count("(") <= before.count(")"):
                bad.append(m.group(0))
    return bad


# --- the pages ---------------------------------------------------------------------------------
@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_measured_figure_names_its_command(page):
    assert not figures_without_command(page.read_text()), figures_without_command(page.read_text())


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(page):
    assert not broken_links(page), broken_links(page)


def test_every_docs_page_is_linked_from_the_readme():
    missing = [p.name for p in DOCS if p.resolve() not in linked_pages(README)]
    assert DOCS and not missing, missing


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_equation_labels_are_asides_to_their_names(page):
    assert not bare_equation_labels(page.read_text()), bare_equation_labels(page.read_text())


def test_the_readme_is_a_landing_page():
    text = README.read_text()
    assert len(text.splitlines()) <= 250
    assert not EQ_LABEL.findall(SPAN.sub("", prose(text))), "the README names equations in words only"
    heads = [h for h, _ in sections(text)]
    order = ["## Two commands on a fresh machine", "## Three uses", "### 1. Drop the FMU into an FMI tool",
             "### 2. `make cosim`", "### 3. A robustness report for your own plant", "## Where everything else is"]
    assert [h for h in heads if h in order] == order
    assert "docs/img/fig2.png" in text and (ROOT / "docs" / "img" / "fig2.png").stat().st_size > 10_000


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_nothing_of_the_retired_sweep_is_left(page):
    text = page.read_text()
    assert "sweep.json" not in text and "band_vs_h" not in text
    for m in re.finditer(r"twist-fmi sweep", text):
        assert "retired" in text[max(0, m.start() - 40):m.start()], text[m.start() - 80:m.end() + 40]


# --- the helpers fail where they should -----------------------------------------------------------
def test_synthetic_a_figure_without_its_command_is_found():
    page = "# T\n\nIt took 3.2 s.\n\n## B\n\nThe band is 7.655e-04 here.\n\n## C\n\nNo figure, 4 steps.\n"
    assert figures_without_command(page) == ["# T: ['3.2 s']", "## B: ['7.655e-04']"]
    assert figures_without_command(page.replace("It took", "`make cosim` took")) == ["## B: ['7.655e-04']"]
    assert not figures_without_command("## A\n\n```\n$ twist-fmi band\n... 1.28 s\n```\n")
    assert not figures_without_command("## A\n\n```\n$ .venv/bin/python x.py\n2.12x and 98.3 %\n```\n")
    assert not figures_without_command("## A\n\n```toml\nT = 2.0  # 2 s\n```\n")   # a value given
    assert figures_without_command("## A\n\n1.94x faster, 16 MiB.\n") == ["## A: ['1.94x', '16 MiB']"]


def test_synthetic_broken_links_and_bare_labels_are_found(tmp_path):
    (tmp_path / "b.md").write_text("# B\n\n## The band (h = 1 ms)\n")
    page = tmp_path / "a.md"
    text = "[ok](b.md) [anchor](b.md#the-band-h--1-ms) [gone](c.md) [no heading](b.md#nope) [web](https://x.org)\n"
    assert broken_links(page, text) == ["c.md: no such file", "b.md#nope: no such heading in b.md"]
    assert bare_equation_labels("the twisting law (eq. u2def) and (the tuning conditions, eq. Rbeta)") == []
    assert bare_equation_labels("as eq. C1 says, and `eq. C2` in code") == ["eq. C1"]


# --- the README's own-plant example ---------------------------------------------------------------
OWN = ROOT / "examples" / "own_plant.toml"
OWN_REPORT = ROOT / "examples" / "own_plant_report.toml"


def test_the_readme_blocks_are_the_own_plant_files():
    blocks = [m.group(2) for m in FENCE.finditer(README.read_text()) if m.group(1) == "toml"]
    for f in (OWN, OWN_REPORT):
        assert f.read_text() in blocks, f"the README shows {f.name} as it is"


def test_the_own_plant_files_load_and_run():
    """The example's plant is the user's FMU beside the files: tests/test_own_plant.py builds one
    (a DC servo with pythonfmu), runs both files on it, and checks what they print."""
    import test_own_plant
    assert test_own_plant.OWN == OWN and test_own_plant.OWN_REPORT == OWN_REPORT
    assert 'fmu = "ServoMotor.fmu"' in OWN.read_text() and 'experiment = "own_plant.toml"' in OWN_REPORT.read_text()
