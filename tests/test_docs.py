"""The user docs stay true: the README is short and its policy table is the registry's, its
Python example and the getting-started scenario file run, the pages carry no history (commit
hashes, dates), and the tracked tree stays small."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from baselines.policies.registry import policy_table

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# hand-written user pages (history belongs in CHANGELOG.md and docs/decisions/)
USER_PAGES = [README] + sorted(p for p in (ROOT / "docs").rglob("*.md")
                               if "decisions" not in p.parts and "_generated" not in p.parts
                               and p.name != "changelog.md")


def _blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", text, re.S)


def test_readme_is_short_and_has_both_setup_commands():
    text = README.read_text()
    assert len(text.splitlines()) <= 200
    assert "make run" in text and "make test" in text


def test_readme_policy_table_is_the_registry():
    text = README.read_text()
    table = text.split("<!-- policy-table")[1].split("<!-- end policy-table -->")[0]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    want = [(name, dyn, use) for name, dyn, use in policy_table() if dyn != "deprecated"]
    got = []
    for row in rows:
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", row)[1:-1]]
        got.append((cells[0].strip("`").replace("\\|", "|"), cells[1], cells[2].replace("\\|", "|")))
    assert got == want


@pytest.mark.parametrize("page", USER_PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_user_pages_carry_no_history(page):
    text = page.read_text()
    # no commit hashes, no dates but in citations (a bibtex year is not a date)
    assert not re.search(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b", text), "commit hash"
    assert not re.search(r"\b20\d\d-\d\d-\d\d\b", re.sub(r"\((?:\.\./)?decisions/[^)]*\)", "", text)), "date"
    for phrase in ("previous main", "before issue", "re-run with", "no longer reproduce"):
        assert phrase not in text, phrase


def test_readme_links_resolve():
    text = README.read_text()
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        if "://" in target:
            continue
        assert (ROOT / target).exists(), target


def test_readme_python_example_runs():
    code = _blocks(README.read_text(), "python")[0]
    code = code.replace('parallel_env("forest")', 'parallel_env("forest", episode={"max_steps": 25})')
    exec(compile(code, "README.md", "exec"), {})


def test_getting_started_scenario_file_loads(tmp_path):
    from voroflock_env.scenario import load_scenario

    text = (ROOT / "docs" / "getting-started.md").read_text()
    path = tmp_path / "my-map.yaml"
    path.write_text(_blocks(text, "yaml")[0])
    scenario = load_scenario(str(path))
    assert scenario.vehicles.count == 20 and len(scenario.map.obstacles) == 2


def test_tracked_files_stay_small():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    files = [ROOT / f for f in out.decode().split("\0") if f]
    total = sum(f.stat().st_size for f in files if f.is_file())
    assert total <= 8 * 2**20, f"{total / 2**20:.1f} MiB tracked"
    generated = [f for f in files if "tfevents" in f.name or f.name in ("final_model.zip", "progress.csv")
                 or "docs/benchmark" in str(f)]
    assert not generated, generated[:5]
