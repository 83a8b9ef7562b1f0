"""The pages and the raw files they quote: every cited file exists, every raw file says how
it was made.

A page (README.md, CHANGELOG.md, docs/*.md, the READMEs in benchmarks/) cites a raw file as
a path (``benchmarks/results/NAME``, ``benchmarks/experiments/NAME``, a glob such as
``lammps_*.txt`` or a template such as ``error_<part>.csv``), as a bare file name in
backticks (``engine_parts.txt``, looked up in both folders), as a script
(``benchmarks/NAME.py``) or as a relative link or image. Each must name something that
exists.

Every file in benchmarks/results/ opens with a header of ``#`` lines that names the command
that made it and its date (YYYY-MM-DD). CSV and JSON files cannot carry one (the scripts
that append their rows read them back): such a file needs a sidecar with its command and
date, the ``.txt`` of the same stem written by the same run (``creep_rate_n2000.txt`` for
``creep_rate_n2000.csv``) or another file in benchmarks/results/ whose header names it
(``local_rheology_runs.txt`` for ``local_rheology_*.csv``). Every file in
benchmarks/experiments/ is described in that folder's README.
"""

import fnmatch
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
RESULTS = ROOT / "benchmarks" / "results"
EXPERIMENTS = ROOT / "benchmarks" / "experiments"
PAGES = sorted(
    [ROOT / "README.md", ROOT / "CHANGELOG.md", *(ROOT / "docs").glob("*.md")]
    + [p for p in (ROOT / "benchmarks" / "README.md", EXPERIMENTS / "README.md") if p.exists()]
)

_NAME = r"[A-Za-z0-9_.*<>\-]+"
#: benchmarks/results/X, benchmarks/experiments/X (X may be a glob or a <template>).
_RAW_PATH = re.compile(rf"benchmarks/(results|experiments)/({_NAME})")
#: benchmarks/X.py or .cc, not inside one of the two folders.
_SCRIPT = re.compile(r"(?<![\w/])benchmarks/([A-Za-z0-9_]+\.(?:py|cc|md))")
#: a bare raw-file name in backticks.
_BARE = re.compile(r"`([A-Za-z0-9_*<>\-]+\.(?:txt|csv|json|patch))`")
#: a relative markdown link or image target.
_LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")

_DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")
_COMMAND = re.compile(r"(?:^|[\s:(`])(?:python3?\s+\S+\.py|jaxcreep\s+[a-z-]+)")


def _glob(name: str) -> str:
    """A cited name as a glob: ``error_<part>.csv`` -> ``error_*.csv``."""
    return re.sub(r"<[^>]*>", "*", name.rstrip(".,;:"))


def _matches(folder: Path, name: str) -> list[Path]:
    pattern = _glob(name)
    if not folder.is_dir():
        return []
    return [p for p in folder.iterdir() if fnmatch.fnmatchcase(p.name, pattern)]


def citations(text: str) -> list[tuple[str, list[Path]]]:
    """Every raw file, script and local link a page's text cites, with what it resolves to
    (an empty list: it names nothing that exists)."""
    out = []
    for folder, name in _RAW_PATH.findall(text):
        base = RESULTS if folder == "results" else EXPERIMENTS
        out.append((f"benchmarks/{folder}/{name}", _matches(base, name)))
    for name in _SCRIPT.findall(text):
        path = ROOT / "benchmarks" / name
        out.append((f"benchmarks/{name}", [path] if path.exists() else []))
    for name in _BARE.findall(text):
        out.append((name, _matches(RESULTS, name) + _matches(EXPERIMENTS, name)))
    return out


def _links(page: Path) -> list[tuple[str, bool]]:
    out = []
    for target in _LINK.findall(page.read_text()):
        if re.match(r"[a-z]+:", target):  # https:, mailto:
            continue
        out.append((target, (page.parent / target).exists()))
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_cited_files_exist(page):
    text = page.read_text()
    missing = [name for name, found in citations(text) if not found]
    missing += [target for target, ok in _links(page) if not ok]
    assert not missing, f"{page.relative_to(ROOT)} cites files that do not exist: {missing}"


def test_citation_check_can_fail():
    """The scan finds each form of citation, and a name that is not there fails it."""
    text = (
        "`benchmarks/results/no_such_file.txt`, `benchmarks/results/lammps_*.txt`, "
        "`benchmarks/results/error_<part>.csv`, `python benchmarks/no_such.py`, "
        "(`no_such_either.csv`), `engine_parts.txt`"
    )
    found = dict(citations(text))
    assert found["benchmarks/results/no_such_file.txt"] == []
    assert found["benchmarks/no_such.py"] == []
    assert found["no_such_either.csv"] == []
    assert found["benchmarks/results/lammps_*.txt"]
    assert found["benchmarks/results/error_<part>.csv"]
    assert found["engine_parts.txt"]


def header(path: Path) -> str:
    """The leading ``#`` lines of a text file ('' if it has none)."""
    lines = []
    with open(path, errors="replace") as f:
        for line in f:
            if not line.startswith("#"):
                break
            lines.append(line)
    return "".join(lines)


def _complete(text: str) -> bool:
    return bool(_DATE.search(text)) and bool(_COMMAND.search(text))


def _results():
    return sorted(p for p in RESULTS.iterdir() if p.is_file())


@pytest.mark.parametrize("path", _results(), ids=lambda p: p.name)
def test_result_file_has_a_header(path):
    own = header(path)
    if own:
        assert _DATE.search(own), f"{path.name}: its header gives no date (YYYY-MM-DD)"
        assert _COMMAND.search(own), f"{path.name}: its header names no command"
        return
    assert path.suffix in (".csv", ".json"), (
        f"{path.name} opens with no '#' header naming its command and date"
    )
    same_stem = path.with_suffix(".txt")
    sidecars = [
        p.name
        for p in _results()
        if p != path and (p == same_stem or path.name in header(p)) and _complete(header(p))
    ]
    assert sidecars, (
        f"{path.name} has no header of its own (a {path.suffix} file cannot), no "
        f"{same_stem.name} beside it, and no other file in benchmarks/results/ names it in a "
        "header with its command and date"
    )


def test_header_check_can_fail(tmp_path):
    bare = tmp_path / "bare.txt"
    bare.write_text("N = 500: 12.5 us\n")
    dated = tmp_path / "dated.txt"
    dated.write_text("# 2026-12-15, commit abc1234\nN = 500: 12.5 us\n")
    full = tmp_path / "full.txt"
    full.write_text("# python benchmarks/throughput.py steps\n# 2026-12-15, commit abc1234\n")
    assert header(bare) == "" and not _complete(header(dated)) and _complete(header(full))


def test_experiments_described():
    """benchmarks/experiments/README.md names every file of that folder."""
    readme = (EXPERIMENTS / "README.md").read_text()
    undescribed = [
        p.name for p in EXPERIMENTS.iterdir() if p.name != "README.md" and p.name not in readme
    ]
    assert not undescribed, f"benchmarks/experiments/README.md does not describe {undescribed}"
