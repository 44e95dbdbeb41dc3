"""`skylane results`: a committed study pruned to its report, its cells restored from git history (every sha256
checked), its --report-only REPORT.md byte for byte the committed one, a resume that goes on, weights re-trained to
the same bits; and the clear errors outside a clone, in a shallow one, on a damaged manifest."""

from __future__ import annotations

import json
import shutil
import subprocess
import types
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from skylane.cli import results_app
from skylane.experiments.archive import MANIFEST_FILE, ArchiveError, read_manifest, restore
from skylane.experiments.executors import InlineExecutor
from skylane.experiments.runner import POLICY_FILE
from skylane.paper import study as study_module
from skylane.paper.budget import Budget
from skylane.paper.study import load_variants, run_study

COMMAND = "skylane study ablations --out docs/results/tiny"  # the command both reports record
BUDGET = Budget("tiny", episodes=1, seeds=1, eval_episodes=2, n_bs_values=(5,))  # the smallest learned cell


def _git(cwd: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout


def _study(folder: Path, **kwargs):
    return run_study(
        folder, [load_variants()["paper"]], BUDGET, executor=InlineExecutor(), progress=False, command=COMMAND,
        **kwargs,
    )  # fmt: skip


def _cli(root: Path, *args: str):
    app = typer.Typer()
    app.add_typer(results_app, name="results")
    return CliRunner().invoke(app, ["results", *args, "--root", str(root)])


@pytest.fixture(scope="module")
def pruned_repo(tmp_path_factory):
    """A git repo whose first commit holds a tiny study (one BDDQN cell of one training episode and the three rule
    cells, its report drawn with --report-only, as docs/results' are) and whose second commit prunes it."""
    repo = tmp_path_factory.mktemp("repo")
    study = repo / "docs" / "results" / "tiny"
    with pytest.MonkeyPatch.context() as m:
        # the report's one line that no rerun repeats is its wall time: a fixed clock makes it repeatable
        m.setattr(study_module, "time", types.SimpleNamespace(perf_counter=lambda: 0.0))
        _study(study)
        _study(study, report_only=True)
    (repo / ".gitignore").write_text("docs/results/*/cells/*/work/\n")
    _git(repo, "init", "-q", "-b", "main")
    _git(repo, "config", "user.email", "t@example.org")
    _git(repo, "config", "user.name", "t")
    _git(repo, "add", "-A")
    _git(repo, "commit", "-q", "-m", "the study")
    committed = {p.relative_to(study).as_posix(): p.read_bytes() for p in study.rglob("*") if p.is_file()}
    result = _cli(repo / "docs" / "results", "prune", "tiny")
    assert result.exit_code == 0, result.output
    _git(repo, "add", "-A")
    _git(repo, "commit", "-q", "-m", "prune")
    return repo, committed


def test_prune_keeps_the_report_and_lists_each_cell_file_with_its_sha256(pruned_repo):
    repo, committed = pruned_repo
    study = repo / "docs" / "results" / "tiny"
    left = [p.relative_to(study).parts for p in study.rglob("*") if p.is_file() and "cells" in p.parts]
    assert left and all("work" in parts for parts in left)  # the learner's own files, never committed, stay
    assert not (study / "eval_episodes.csv").exists()
    for kept in ("REPORT.md", "summary.json", "study.json"):
        assert (study / kept).read_bytes() == committed[kept]
    assert any(p.suffix == ".png" for p in (study / "figures").iterdir())
    manifest = read_manifest(study)
    assert manifest["commit"] == _git(repo, "rev-parse", "HEAD~1").strip()
    cell_files = {rel for rel in committed if rel.startswith("cells/") and "/work/" not in rel}
    assert cell_files <= set(manifest["files"]) and any(rel.endswith(POLICY_FILE) for rel in cell_files)
    assert "REPORT.md" not in manifest["files"]
    listing = _cli(repo / "docs" / "results", "list")
    assert listing.exit_code == 0 and "tiny: 0 finished cells here" in listing.output
    assert f"at commit {manifest['commit'][:12]}" in listing.output


def test_a_restored_study_reports_byte_for_byte_and_resumes(pruned_repo, tmp_path, monkeypatch):
    repo, committed = pruned_repo
    clone = tmp_path / "clone"
    _git(tmp_path, "clone", "-q", str(repo), str(clone))
    study = clone / "docs" / "results" / "tiny"
    result = _cli(clone / "docs" / "results", "restore", "tiny")
    assert result.exit_code == 0, result.output
    assert "files restored" in result.output and "every sha256 checked" in result.output
    for rel, data in committed.items():
        if rel.startswith("cells/") and "/work/" not in rel:
            assert (study / rel).read_bytes() == data, rel

    def never(cell, work_dir):
        raise AssertionError(f"a restored study ran cell {cell.label}")

    monkeypatch.setattr(study_module, "time", types.SimpleNamespace(perf_counter=lambda: 0.0))
    _study(study, run_cell=never, report_only=True)
    assert (study / "REPORT.md").read_bytes() == committed["REPORT.md"]
    assert (study / "summary.json").read_bytes() == committed["summary.json"]
    sweep, _ = _study(study, run_cell=never)  # a resume: every cell is done, none runs
    assert not sweep.ran and len(sweep.skipped) == 4
    assert (study / "REPORT.md").read_bytes() == committed["REPORT.md"]


def test_a_restored_study_without_its_weights_resumes_without_training(pruned_repo, tmp_path):
    """Git keeps few weights (.gitignore): a restored cell without its policy file is done, not damaged, so the
    study's command goes on with the cells it lacks instead of training every learned cell again; a policy file that
    is there but holds other bytes is damage, and that cell alone runs again."""
    repo, _ = pruned_repo
    out = tmp_path / "tiny"
    restore(repo / "docs" / "results" / "tiny", out)
    (cell,) = [p for p in (out / "cells").iterdir() if (p / POLICY_FILE).is_file()]
    (cell / POLICY_FILE).unlink()

    def never(cell, work_dir):
        raise AssertionError(f"a restored study without weights ran cell {cell.label}")

    sweep, _ = _study(out, run_cell=never)
    assert not sweep.ran and not sweep.damaged and len(sweep.skipped) == 4
    (cell / POLICY_FILE).write_bytes(b"other weights")
    sweep, _ = _study(out)
    assert len(sweep.ran) == 1 and sweep.damaged[0].endswith(
        f"{POLICY_FILE} does not match its sha256 in result.json"
    )


def test_weights_are_a_cache_the_study_trains_again_to_the_same_bits(pruned_repo, tmp_path):
    """A learned cell without its weights (and its result.json) is trained again by the study's own command: the
    same policy file, byte for byte, and the same tables."""
    repo, committed = pruned_repo
    out = tmp_path / "tiny"
    restore(repo / "docs" / "results" / "tiny", out)
    (cell,) = [p for p in (out / "cells").iterdir() if (p / POLICY_FILE).is_file()]
    (cell / POLICY_FILE).unlink()
    (cell / "result.json").unlink()
    sweep, _ = _study(out)
    assert len(sweep.ran) == 1
    rel = cell.relative_to(out).as_posix()
    for name in (POLICY_FILE, "train.csv.gz", "eval.csv.gz"):
        assert (cell / name).read_bytes() == committed[f"{rel}/{name}"], name


def test_restore_refuses_outside_a_clone_in_a_shallow_one_and_on_other_bytes(pruned_repo, tmp_path):
    repo, _ = pruned_repo
    copy = tmp_path / "copy" / "tiny"
    shutil.copytree(repo / "docs" / "results" / "tiny", copy)
    result = _cli(copy.parent, "restore", "tiny")
    assert result.exit_code == 2 and "not inside a git clone" in result.output
    shallow = tmp_path / "shallow"
    _git(tmp_path, "clone", "-q", "--depth", "1", f"file://{repo}", str(shallow))
    result = _cli(shallow / "docs" / "results", "restore", "tiny")
    assert result.exit_code == 2 and "is not in the clone" in result.output and "--unshallow" in result.output
    # a file already there with other bytes is not overwritten
    out = tmp_path / "out"
    manifest = read_manifest(repo / "docs" / "results" / "tiny")
    victim = out / sorted(manifest["files"])[0]
    victim.parent.mkdir(parents=True)
    victim.write_bytes(b"mine")
    with pytest.raises(ArchiveError, match="other bytes"):
        restore(repo / "docs" / "results" / "tiny", out)
    assert victim.read_bytes() == b"mine"
    with pytest.raises(ArchiveError, match="inside the study"):
        restore(repo / "docs" / "results" / "tiny", repo / "docs" / "results" / "tiny" / "again")
    # a manifest whose sha256 does not match the commit's file names it
    damaged = tmp_path / "damaged"
    _git(tmp_path, "clone", "-q", str(repo), str(damaged))
    path = damaged / "docs" / "results" / "tiny" / MANIFEST_FILE
    data = json.loads(path.read_text())
    first = sorted(data["files"])[0]
    data["files"][first] = "0" * 64
    path.write_text(json.dumps(data))
    with pytest.raises(ArchiveError, match="does not match the manifest"):
        restore(path.parent)
    assert not (path.parent / first).exists()
    result = _cli(damaged / "docs" / "results", "restore", "../../x")
    assert result.exit_code == 2 and "not a folder under" in result.output
