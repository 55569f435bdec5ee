"""The commands README.md shows exist as written: every ``make`` target is a Makefile rule,
every ``python -m`` module is a module of this tree, every config or folder it names is there,
and the cheap ones answer ``--help``. (What they print is tested where they are built.)"""

from __future__ import annotations

import importlib
import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def commands(text: str) -> list[str]:
    """The shell commands of the Markdown's ``bash`` blocks, continuation lines joined and
    comments dropped."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        joined = re.sub(r"\\\n\s*", " ", block)
        for line in joined.splitlines():
            line = " ".join(line.split("  #")[0].split())
            if line and not line.startswith("#"):
                out.append(line)
    return out


def test_the_parser_reads_blocks_continuations_and_comments():
    text = "x\n```bash\nmake train   # note\n# only a comment\npython -m a.b \\\n    --c d\n```\n"
    assert commands(text) == ["make train", "python -m a.b --c d"]


def test_every_readme_command_names_what_exists():
    cmds = commands((ROOT / "README.md").read_text())
    assert any(c.startswith("make train") for c in cmds)
    assert any(c.startswith("make test") for c in cmds)
    rules = set(re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), flags=re.M))
    modules = set()
    for cmd in cmds:
        words = cmd.split()
        if words[0] == "make":
            assert words[1] in rules, f"README: make {words[1]}: no such Makefile rule"
        modules.update(words[i + 1] for i, w in enumerate(words[:-1]) if w == "-m")
        for w in words:
            if w.startswith("experiments/configs/") and w.endswith(".py"):
                assert (ROOT / w).is_file(), f"README names {w}: no such file"
    assert modules, "README shows no python -m command"
    sys.path.insert(0, str(ROOT))
    for mod in sorted(modules):
        if mod in ("venv", "mujoco.viewer"):
            continue
        assert importlib.util.find_spec(mod) is not None, f"README: python -m {mod}: no module"


def test_the_readme_commands_answer_help(capsys):
    """Each project command's ``--help``, in this process (its ``main``, as ``python -m`` runs
    it; a subprocess each cost a second of imports)."""
    cmds = commands((ROOT / "README.md").read_text())
    mods = sorted({w.split()[2] for w in cmds if w.startswith("python -m experiments.")})
    assert len(mods) >= 6
    for mod in mods:
        spec = importlib.util.find_spec(mod)
        module = importlib.import_module(
            f"{mod}.__main__" if spec.submodule_search_locations else mod
        )
        with pytest.raises(SystemExit) as e:
            module.main(["--help"])
        assert e.value.code in (0, None), mod
        assert "usage" in capsys.readouterr().out.lower(), mod


#: A figure as the README prints it: "37.0 ± 1.7" (mean ± sd) or a bare "33.3".
FIGURE = re.compile(r"\d+\.\d+(?: ± \d+\.\d+)?")


def cited_rows(text: str) -> list[tuple[str, Path]]:
    """``(row, folder)`` for every Markdown table row of ``text`` that links a results or
    pretrained folder, the figures of the row without its links."""
    out = []
    for line in text.splitlines():
        links = re.findall(r"\]\((experiments/(?:results|pretrained)/[^)#]+)", line)
        if line.startswith("|") and links:
            folder = ROOT / links[-1]
            folder = folder if folder.is_dir() else folder.parent
            out.append((re.sub(r"\[[^\]]*\]\([^)]*\)", "", line), folder))
    return out


def test_the_figures_checker_can_fail(tmp_path):
    (tmp_path / "README.md").write_text("SR 37.0 ± 1.7 and 12.5\n")
    row = "| x | 37.0 ± 1.7 | 12.5 | 99.9 |"
    assert _missing(row, tmp_path) == ["99.9"]


def _missing(row: str, folder: Path) -> list[str]:
    text = "\n".join(p.read_text() for p in folder.rglob("*.md"))
    return [f for f in FIGURE.findall(row) if f not in text]


def test_every_results_figure_is_in_the_folder_it_cites():
    """Each figure of a README table row that links a results folder is printed by a
    Markdown file of that folder (its README, tables.md, claims.md, a summary)."""
    rows = cited_rows((ROOT / "README.md").read_text())
    assert len(rows) >= 10, "README's results table links fewer folders than it should"
    for row, folder in rows:
        assert folder.is_dir(), f"README cites {folder}: no such folder"
        missing = _missing(row, folder)
        assert not missing, f"README: {missing} not in {folder.relative_to(ROOT)}: {row[:80]}"


def test_make_trains_table_is_the_shipped_runs():
    """The table under "make train" is the shipped run's committed tables.md, figure by figure."""
    text = (ROOT / "README.md").read_text()
    starts = ("| neonav_resnest |", "| random walk | 1")
    rows = [r for r in text.splitlines() if r.startswith(starts)]
    assert len(rows) == 2
    for row in rows:
        assert not _missing(row, ROOT / "experiments" / "pretrained" / "default"), row
