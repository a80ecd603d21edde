"""Bad input and faults: every case asserts the exit status, the one-line message (naming the
file or key) and what is on disk afterwards. Signals and concurrent writers use real
processes and real signals."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from sapi_sumo.cli import main as cli
from sapi_sumo.io import claim_folder, sha256_of

REPO = Path(__file__).resolve().parent.parent


# ------------------------------------------------------------------------------- helpers


def run(argv, capsys) -> tuple[int, list[str], str]:
    """The CLI in this process: (status, stderr lines, stdout)."""
    code = cli([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, [ln for ln in captured.err.splitlines() if ln.strip()], captured.out


def one_line(err: list[str], *needles: str) -> str:
    """The last stderr line is the error; it starts on its own line and names the needles."""
    assert err, "no message"
    line = err[-1]
    assert line.startswith("sapi-sumo "), err
    for needle in needles:
        assert str(needle) in line, (needle, line)
    assert "Traceback" not in "\n".join(err)
    return line


def snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def write_profile(path: Path, dataset: dict, train: dict | None = None) -> Path:
    def value(v):
        return json.dumps(list(v) if isinstance(v, tuple) else v)

    lines = ["[dataset]"] + [f"{k} = {value(v)}" for k, v in dataset.items()]
    train = {"epochs": 1, "batch_size": 16, "workers": 0, "device": "cpu", **(train or {})}
    lines += ["", "[train]"] + [f"{k} = {value(v)}" for k, v in train.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


SMALL = {
    "scenarios": ["t_priority"],
    "densities": ["medium"],
    "runs_per_density": 3,
    "warmup_s": 20.0,
    "duration_s": 16.0,
    "rows_per_group": 64,
}


@pytest.fixture
def small_profile(tmp_path) -> Path:
    return write_profile(tmp_path / "small.toml", SMALL)


@pytest.fixture(scope="module")
def small_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("safety")
    profile = write_profile(root / "small.toml", SMALL)
    assert (
        cli(["dataset", "--profile", str(profile), "--data", str(root / "data"), "--workers", "1"])
        == 0
    )
    return root / "data"


@pytest.fixture(scope="module")
def cv_run(small_data, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("safety-runs")
    profile = write_profile(root / "small.toml", SMALL)
    argv = ["train", "--model", "constant_velocity", "--profile", str(profile)]
    assert cli(argv + ["--data", str(small_data), "--run", str(root / "cv")]) == 0
    return root / "cv"


def foreign_folder(path: Path) -> dict[str, bytes]:
    (path / ".git").mkdir(parents=True)
    (path / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    (path / "notes.txt").write_text("my notes\n")
    (path / "code.py").write_text("print('hello')\n")
    return snapshot(path)


def shards(root: Path) -> list[Path]:
    """Finished shards (not the temporary files of a write in progress)."""
    return [p for p in sorted(root.glob("*/*.parquet")) if not p.name.startswith(".")]


def shard_hashes(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): sha256_of(p) for p in shards(root)}


def temp_files(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if ".tmp-" in p.name]


def group_members(pgid: int) -> list[int]:
    """PIDs of live (non-zombie) processes in process group `pgid`."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = text[text.rindex(")") + 2 :].split()
        if fields[0] != "Z" and int(fields[2]) == pgid:
            pids.append(int(stat.parent.name))
    return pids


def wait_for(condition, timeout_s: float, what: str) -> float:
    start = time.monotonic()
    while not condition():
        if time.monotonic() - start > timeout_s:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.05)
    return time.monotonic() - start


def spawn(argv) -> subprocess.Popen:
    """`python -m sapi_sumo ...` in its own process group (as a shell runs a job)."""
    return subprocess.Popen(
        [sys.executable, "-m", "sapi_sumo", *map(str, argv)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


# ------------------------------------------------------------------------- data loss


def test_dataset_overwrite_refuses_a_folder_of_other_files(tmp_path, small_profile, capsys):
    target = tmp_path / "checkout"
    before = foreign_folder(target)
    code, err, _ = run(
        ["dataset", "--profile", small_profile, "--data", target, "--overwrite"], capsys
    )
    line = one_line(err, target, "not written by sapi-sumo")
    assert code == 2 and "--overwrite" not in line  # the refusal does not invite the flag
    assert snapshot(target) == before


def test_dataset_refuses_the_current_checkout(tmp_path, small_profile, capsys, monkeypatch):
    checkout = tmp_path / "repo"
    before = foreign_folder(checkout)
    monkeypatch.chdir(checkout)
    code, err, _ = run(
        ["dataset", "--profile", small_profile, "--data", ".", "--overwrite"], capsys
    )
    assert code == 2
    one_line(err, "not written by sapi-sumo")
    assert snapshot(checkout) == before and (checkout / ".git" / "HEAD").is_file()


def test_dataset_overwrite_keeps_a_foreign_file_inside_a_dataset(small_data, tmp_path, capsys):
    data = tmp_path / "data"
    shutil.copytree(small_data, data)
    (data / "my-analysis.csv").write_text("a,b\n1,2\n")
    before = snapshot(data)
    profile = write_profile(tmp_path / "other.toml", {**SMALL, "stride_steps": 2})
    code, err, _ = run(["dataset", "--profile", profile, "--data", data, "--overwrite"], capsys)
    assert code == 2
    one_line(err, data, "my-analysis.csv", "did not write")
    assert snapshot(data) == before


def test_dataset_overwrite_replaces_only_its_own_files(small_data, tmp_path, capsys):
    data = tmp_path / "data"
    shutil.copytree(small_data, data)
    profile = write_profile(tmp_path / "other.toml", {**SMALL, "stride_steps": 8})
    code, err, _ = run(["dataset", "--profile", profile, "--data", data], capsys)
    assert code == 2
    one_line(err, "config.json", "another config", "--overwrite")
    assert run(["dataset", "--profile", profile, "--data", data, "--overwrite"], capsys)[0] == 0
    config = json.loads((data / "config.json").read_text())
    assert config["dataset"]["stride_steps"] == 8


def test_eval_keeps_an_existing_report_without_overwrite(small_data, cv_run, tmp_path, capsys):
    report = tmp_path / "report"
    argv = ["eval", "--data", small_data, "--runs", cv_run, "--report", report]
    assert run(argv, capsys)[0] == 0
    (report / "results.md").write_text("an earlier report, edited by hand\n")
    before = snapshot(report)
    code, err, _ = run(argv, capsys)
    assert code == 2
    one_line(err, report, "--overwrite")
    assert snapshot(report) == before
    assert run(argv + ["--overwrite"], capsys)[0] == 0
    assert "edited by hand" not in (report / "results.md").read_text()


def test_eval_never_replaces_a_folder_holding_other_files(small_data, cv_run, tmp_path, capsys):
    report = tmp_path / "reports"
    before = foreign_folder(report)
    argv = ["eval", "--data", small_data, "--runs", cv_run, "--report", report, "--overwrite"]
    code, err, _ = run(argv, capsys)
    assert code == 2
    one_line(err, report, "not written by sapi-sumo")
    assert snapshot(report) == before


def test_eval_overwrite_refuses_a_report_with_a_foreign_file(small_data, cv_run, tmp_path, capsys):
    report = tmp_path / "report"
    argv = ["eval", "--data", small_data, "--runs", cv_run, "--report", report]
    assert run(argv, capsys)[0] == 0
    (report / "draft.docx").write_text("my paper draft\n")
    before = snapshot(report)
    code, err, _ = run(argv + ["--overwrite"], capsys)
    assert code == 2
    one_line(err, "draft.docx")
    assert snapshot(report) == before


def test_simulate_refuses_a_foreign_out_folder(tmp_path, capsys):
    out = tmp_path / "mine"
    before = foreign_folder(out)
    argv = ["simulate", "--scenario", "t_priority", "--density", "low", "--runs", "1"]
    code, err, _ = run(argv + ["--duration-s", "5", "--out", out, "--overwrite"], capsys)
    assert code == 2
    one_line(err, out, "not written by sapi-sumo")
    assert snapshot(out) == before


def test_simulate_overwrite_keeps_a_run_folder_with_a_foreign_file(tmp_path, capsys):
    out = tmp_path / "tracks"
    argv = ["simulate", "--scenario", "t_priority", "--density", "low", "--runs", "1"]
    argv += ["--duration-s", "5", "--out", out, "--workers", "1"]
    assert run(argv, capsys)[0] == 0
    (run_dir,) = [p for p in out.iterdir() if not p.name.startswith(".")]
    (run_dir / "plot.png").write_bytes(b"not ours")
    before = snapshot(out)
    code, err, _ = run(argv + ["--overwrite"], capsys)
    assert code == 2
    one_line(err, "plot.png", "not replacing")
    assert snapshot(out) == before


def test_train_refuses_a_foreign_run_folder(small_data, small_profile, tmp_path, capsys):
    target = tmp_path / "project"
    before = foreign_folder(target)
    argv = ["train", "--model", "constant_velocity", "--profile", small_profile]
    code, err, _ = run(argv + ["--data", small_data, "--run", target, "--overwrite"], capsys)
    assert code == 2
    one_line(err, target, "not written by sapi-sumo")
    assert snapshot(target) == before


def test_train_overwrite_keeps_a_foreign_file_in_a_run(
    cv_run, small_data, small_profile, tmp_path, capsys
):
    target = tmp_path / "cv"
    shutil.copytree(cv_run, target)
    (target / "notes.md").write_text("why this run matters\n")
    before = snapshot(target)
    argv = ["train", "--model", "constant_velocity", "--profile", small_profile, "--data"]
    code, err, _ = run(argv + [small_data, "--run", target, "--overwrite"], capsys)
    assert code == 2
    one_line(err, "notes.md")
    assert snapshot(target) == before


def test_train_all_refuses_a_foreign_run_folder(small_data, small_profile, tmp_path, capsys):
    root = tmp_path / "runs"
    before = foreign_folder(root / "constant_velocity-small")
    argv = ["train-all", "constant_velocity", "--profile", small_profile, "--data", small_data]
    code, err, _ = run(argv + ["--runs-root", root, "--overwrite"], capsys)
    assert code == 2
    one_line(err, "constant_velocity-small", "not written by sapi-sumo")
    assert snapshot(root / "constant_velocity-small") == before


def test_render_frame_refuses_a_foreign_folder_and_an_existing_frame(small_data, tmp_path, capsys):
    run_dir = sorted((small_data / "tracks").iterdir())[0]
    photos = tmp_path / "photos"
    before = foreign_folder(photos)
    code, err, _ = run(["render-frame", "--tracks", run_dir, "--out", photos], capsys)
    assert code == 2
    one_line(err, photos, "not written by sapi-sumo")
    assert snapshot(photos) == before
    frames = tmp_path / "frames"
    assert run(["render-frame", "--tracks", run_dir, "--out", frames], capsys)[0] == 0
    first = snapshot(frames)
    code, err, _ = run(["render-frame", "--tracks", run_dir, "--out", frames], capsys)
    assert code == 2
    one_line(err, ".png", "--overwrite")
    assert snapshot(frames) == first
    assert (
        run(["render-frame", "--tracks", run_dir, "--out", frames, "--overwrite"], capsys)[0] == 0
    )


def test_dataset_stats_never_replaces_a_foreign_file(small_data, tmp_path, capsys):
    picture = tmp_path / "holiday.png"
    picture.write_bytes(b"\x89PNG my holiday")
    for extra in ([], ["--overwrite"]):
        code, err, _ = run(
            ["dataset-stats", "--data", small_data, "--out", picture, *extra], capsys
        )
        assert code == 2
        one_line(err, picture, "not written into a sapi-sumo folder")
        assert picture.read_bytes() == b"\x89PNG my holiday"


def test_networks_never_replace_a_hand_made_net(tmp_path, monkeypatch):
    from sapi_sumo.config import ConfigError
    from sapi_sumo.sumo import build as networks

    shipped = tmp_path / "networks"
    shutil.copytree(
        REPO / "networks" / "t_priority",
        shipped / "t_priority",
        ignore=shutil.ignore_patterns("*.net.xml", "*.sha256"),
    )
    (shipped / "t_priority" / "t_priority.net.xml").write_text("<net>hand-made</net>\n")
    monkeypatch.setattr(networks, "NETWORKS_DIR", shipped)
    with pytest.raises(ConfigError, match="not built by sapi-sumo"):
        networks.build_network("t_priority", force=True)
    assert (shipped / "t_priority" / "t_priority.net.xml").read_text() == "<net>hand-made</net>\n"


# ------------------------------------------------------------------------------ clean stop


# Long enough (30 runs) for a signal to arrive while workers are busy.
BUSY = {**SMALL, "scenarios": ["t_priority", "four_leg_signalised"], "runs_per_density": 5}
BUSY.update(densities=["low", "medium", "high"], warmup_s=60.0, duration_s=40.0)


@pytest.fixture(scope="module")
def busy_reference(tmp_path_factory) -> Path:
    """The uninterrupted build that interrupted ones must end up equal to."""
    root = tmp_path_factory.mktemp("busy")
    profile = write_profile(root / "busy.toml", BUSY)
    assert (
        cli(["dataset", "--profile", str(profile), "--data", str(root / "data"), "--workers", "2"])
        == 0
    )
    return root / "data"


def _start_build(tmp_path: Path, data: Path) -> subprocess.Popen:
    profile = write_profile(tmp_path / "busy.toml", BUSY)
    proc = spawn(["dataset", "--profile", profile, "--data", data, "--workers", "2"])
    wait_for(lambda: bool(shards(data)), 180, "the first finished shard")
    return proc


def _finish_and_compare(data: Path, reference: Path, capsys) -> None:
    profile = data.parent / "busy.toml"
    assert run(["dataset", "--profile", profile, "--data", data, "--workers", "2"], capsys)[0] == 0
    assert not temp_files(data)
    assert shard_hashes(data) == shard_hashes(reference)  # as an uninterrupted build
    manifest = json.loads((data / "manifest.json").read_text())
    assert {s["path"]: s["sha256"] for s in manifest["shards"]} == shard_hashes(data)


def test_ctrl_c_stops_a_parallel_build_fast_and_a_restart_completes(
    tmp_path, busy_reference, capsys
):
    data = tmp_path / "data"
    proc = _start_build(tmp_path, data)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole job
    started = time.monotonic()
    _out, err = proc.communicate(timeout=30)
    assert time.monotonic() - started < 8, "Ctrl-C took too long"
    assert proc.returncode == 130, err
    assert "shards finished and kept" in err.strip().splitlines()[-1]
    kept = shard_hashes(data)
    assert 0 < len(kept) < 30 and not (data / "manifest.json").exists()
    assert not temp_files(data)
    assert wait_for(lambda: not group_members(proc.pid), 10, "workers to exit") < 10
    for path, digest in kept.items():  # a finished shard is a whole one
        assert pq.read_metadata(data / path).num_rows > 0 and len(digest) == 64
    _finish_and_compare(data, busy_reference, capsys)


def test_sigterm_stops_the_parent_and_its_workers(tmp_path, busy_reference, capsys):
    data = tmp_path / "data"
    proc = _start_build(tmp_path, data)
    os.kill(proc.pid, signal.SIGTERM)  # what `timeout`, Docker and Slurm send: the parent only
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err
    assert "terminated" in err.strip().splitlines()[-1]
    wait_for(lambda: not group_members(proc.pid), 10, "workers to exit")
    _finish_and_compare(data, busy_reference, capsys)


def test_kill_9_of_the_parent_leaves_no_worker_running(tmp_path, busy_reference, capsys):
    data = tmp_path / "data"
    proc = _start_build(tmp_path, data)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    wait_for(lambda: not group_members(proc.pid), 10, "orphaned workers to exit")
    _finish_and_compare(data, busy_reference, capsys)  # also removes what the kill left


def test_a_restart_removes_temporary_files_of_a_killed_write(
    small_data, small_profile, tmp_path, capsys
):
    data = tmp_path / "data"
    shutil.copytree(small_data, data)
    leftovers = [
        data / "train" / ".t_priority-medium-r0.parquet.tmp-999-abcd.parquet",
        data / "tracks" / ".t_priority-medium-r9.tmp-999-abcd",
        data / ".manifest.json.tmp-999-abcd.json",
    ]
    leftovers[1].mkdir()
    (leftovers[1] / "tracks.parquet").write_bytes(b"half")
    for path in (leftovers[0], leftovers[2]):
        path.write_bytes(b"half a file")
    assert run(["dataset", "--profile", small_profile, "--data", data], capsys)[0] == 0
    assert not temp_files(data)
    assert shard_hashes(data) == shard_hashes(small_data)


def test_train_killed_before_its_first_checkpoint_can_be_rerun(
    small_data, cv_run, small_profile, tmp_path, capsys
):
    run_dir = tmp_path / "cv"
    run_dir.mkdir()
    shutil.copy(cv_run / "config.json", run_dir / "config.json")  # what a kill -9 leaves
    argv = ["train", "--model", "constant_velocity", "--profile", small_profile]
    argv += ["--data", small_data, "--run", run_dir]
    assert run(argv, capsys)[0] == 0
    assert (run_dir / "checkpoint_best.pt").is_file()
    (run_dir / "checkpoint_last.pt").unlink()
    (run_dir / "checkpoint_best.pt").unlink()
    assert run(argv + ["--resume"], capsys)[0] == 0  # --resume with nothing to resume starts over
    assert (run_dir / "checkpoint_last.pt").is_file()


# ------------------------------------------------------------------------------ consistency


def test_a_second_writer_is_refused_with_the_holders_pid(tmp_path, small_profile, capsys):
    data = tmp_path / "data"
    with claim_folder(data, __import__("sapi_sumo.data.builder", fromlist=["x"]).DATASET_FOLDER):
        code, err, _ = run(
            ["dataset", "--profile", small_profile, "--data", data, "--overwrite"], capsys
        )
    assert code == 2
    one_line(err, data, f"PID {os.getpid()}")
    assert sorted(p.name for p in data.iterdir()) == [".lock", ".sapi-sumo.json"]


def test_two_real_builds_into_one_folder(tmp_path, capsys):
    data = tmp_path / "data"
    first = spawn(
        [
            "dataset",
            "--profile",
            write_profile(tmp_path / "busy.toml", BUSY),
            "--data",
            data,
            "--workers",
            "1",
        ]
    )
    wait_for(lambda: (data / "config.json").is_file(), 120, "the first build to claim the folder")
    other = write_profile(tmp_path / "other.toml", {**SMALL, "stride_steps": 2})
    second = spawn(["dataset", "--profile", other, "--data", data, "--overwrite"])
    _out, err = second.communicate(timeout=120)
    assert second.returncode == 2
    assert f"PID {first.pid}" in err.strip().splitlines()[-1] and str(data) in err
    _out, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    manifest = json.loads((data / "manifest.json").read_text())
    assert {s["path"]: s["sha256"] for s in manifest["shards"]} == shard_hashes(data)
    assert json.loads((data / "config.json").read_text())["dataset"]["stride_steps"] == 4


def test_a_shard_changed_after_the_build_is_caught(small_data, small_profile, tmp_path, capsys):
    data = tmp_path / "data"
    shutil.copytree(small_data, data)
    shard = sorted(data.glob("val/*.parquet"))[0]
    raw = bytearray(shard.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # same size, same row count: only the hash can tell
    shard.write_bytes(bytes(raw))
    code, err, _ = run(["verify", "--data", data], capsys)
    assert code == 2
    one_line(err, shard.name, "sha256")
    table = pq.read_table(sorted(small_data.glob("val/*.parquet"))[0])
    pq.write_table(table.slice(0, table.num_rows), shard, compression="none")  # rows equal
    argv = ["train", "--model", "constant_velocity", "--profile", small_profile]
    code, err, _ = run(argv + ["--data", data, "--run", tmp_path / "run"], capsys)
    assert code == 2
    one_line(err, shard.name, "bytes")
    assert not (tmp_path / "run").exists()
    assert run(["verify", "--data", small_data], capsys)[0] == 0


def test_eval_refuses_a_checkpoint_of_another_model(small_data, cv_run, tmp_path, capsys):
    from sapi_sumo.learn.checkpoint import save_checkpoint
    from sapi_sumo.models.registry import create_model

    run_dir = tmp_path / "sapi"
    shutil.copytree(cv_run, run_dir)
    config = json.loads((run_dir / "config.json").read_text())
    config["model"] = {**config["model"], "name": "sapi"}
    (run_dir / "config.json").write_text(json.dumps(config))
    model = create_model("constant_velocity")
    save_checkpoint(
        run_dir / "checkpoint_best.pt",
        model=model,
        optimizer=None,
        scheduler_state={},
        step=0,
        epoch=0,
        config={"model": model.config},
        best_metric=1.0,
    )
    code, err, _ = run(
        ["eval", "--data", small_data, "--runs", run_dir, "--report", tmp_path / "r"], capsys
    )
    assert code == 2
    one_line(err, "checkpoint_best.pt", "constant_velocity", "sapi")
    assert not (tmp_path / "r").exists()


def test_a_failed_start_leaves_nothing_that_claims_the_folder(small_profile, tmp_path, capsys):
    data = tmp_path / "data"
    code, err, _ = run(
        ["dataset", "--profile", small_profile, "--data", data, '--dataset.densities=["rush"]'],
        capsys,
    )
    assert code == 2
    one_line(err, "rush")
    assert not data.exists()
    data.mkdir()  # an empty folder the user made stays as it was
    code, err, _ = run(
        ["dataset", "--profile", small_profile, "--data", data, '--dataset.scenarios=["nope"]'],
        capsys,
    )
    assert code == 2 and list(data.iterdir()) == []
    assert run(["dataset", "--profile", small_profile, "--data", data], capsys)[0] == 0


# ------------------------------------------------------------------------- validate first


@pytest.mark.parametrize(
    "override, key",
    [
        pytest.param("--dataset.metres_per_px=nan", "dataset.metres_per_px", id="nan"),
        pytest.param("--dataset.d_m=inf", "dataset.d_m", id="inf"),
        pytest.param("--dataset.height_px=-96", "dataset.height_px", id="negative-size"),
        pytest.param("--dataset.width_px=0", "dataset.width_px", id="zero-size"),
        pytest.param(
            "--dataset.max_distance_to_junction_m=0",
            "dataset.max_distance_to_junction_m",
            id="zero-distance",
        ),
        pytest.param(
            "--dataset.split_fractions=[0.8, 0.4, -0.2]",
            "dataset.split_fractions",
            id="negative-split",
        ),
        pytest.param(
            "--dataset.split_fractions=[0.6, 0.2, 0.1]", "dataset.split_fractions", id="split-sum"
        ),
        pytest.param("--dataset.duration_s=-5", "dataset.duration_s", id="negative-duration"),
        pytest.param("--dataset.runs_per_density=1", "dataset.runs_per_density", id="empty-split"),
        pytest.param(
            "--dataset.max_samples={train = 0}", "dataset.max_samples.train", id="max-samples"
        ),
    ],
)
def test_bad_dataset_values_are_refused_before_any_work(
    override, key, small_profile, tmp_path, capsys
):
    data = tmp_path / "data"
    code, err, _ = run(["dataset", "--profile", small_profile, "--data", data, override], capsys)
    assert code == 2
    one_line(err, key)
    assert not data.exists()


@pytest.mark.parametrize(
    "extra, needle",
    [
        pytest.param(["--epochs", "0"], "--epochs", id="epochs-zero"),
        pytest.param(["--train.lr=inf"], "train.lr", id="lr-inf"),
        pytest.param(["--train.grad_clip=nan"], "train.grad_clip", id="clip-nan"),
        pytest.param(["--train.batch_size=0"], "train.batch_size", id="batch-zero"),
        pytest.param(["--device", "tpu"], "--device", id="device"),
        pytest.param(["--per_model.sapi.lr=-1"], "train.lr", id="per-model-digits-and-value"),
    ],
)
def test_bad_train_values_are_refused_before_any_work(
    extra, needle, small_data, small_profile, tmp_path, capsys
):
    argv = ["train", "--model", "sapi", "--profile", small_profile, "--data", small_data]
    code, err, _ = run(argv + ["--run", tmp_path / "run", *extra], capsys)
    assert code == 2
    one_line(err, needle)
    assert not (tmp_path / "run").exists()


def test_workers_below_one_and_a_file_for_a_folder(small_profile, small_data, tmp_path, capsys):
    code, err, _ = run(
        ["dataset", "--profile", small_profile, "--data", tmp_path / "d", "--workers", "0"], capsys
    )
    assert code == 2 and not (tmp_path / "d").exists()
    one_line(err, "--workers", "0")
    code, err, _ = run(
        ["simulate", "--scenario", "t_priority", "--workers", "-1", "--out", tmp_path / "t"], capsys
    )
    assert code == 2 and not (tmp_path / "t").exists()
    one_line(err, "--workers")
    a_file = tmp_path / "data.txt"
    a_file.write_text("not a folder\n")
    code, err, _ = run(["dataset", "--profile", small_profile, "--data", a_file], capsys)
    assert code == 2 and a_file.read_text() == "not a folder\n"
    one_line(err, a_file, "is a file")
    code, err, _ = run(
        ["train", "--model", "sapi", "--profile", small_profile, "--data", a_file], capsys
    )
    assert code == 2
    one_line(err, a_file, "is a file")


def test_a_bad_scenario_value_names_the_file_and_key(small_profile, tmp_path, capsys):
    scenario = (REPO / "scenarios" / "t_priority.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(scenario.replace("length_m = 4.6", "length_m = nan", 1))
    code, err, _ = run(
        [
            "dataset",
            "--profile",
            small_profile,
            "--data",
            tmp_path / "d",
            f'--dataset.scenarios=["{bad}"]',
        ],
        capsys,
    )
    assert code == 2 and not (tmp_path / "d").exists()
    one_line(err, bad, "length_m")


def test_an_empty_split_is_an_error_not_a_nan_report(small_data, cv_run, tmp_path, capsys):
    data = tmp_path / "data"
    shutil.copytree(small_data, data)
    manifest = json.loads((data / "manifest.json").read_text())
    manifest["shards"] = [s for s in manifest["shards"] if s["split"] != "test"]
    (data / "manifest.json").write_text(json.dumps(manifest))
    code, err, _ = run(
        ["eval", "--data", data, "--runs", cv_run, "--report", tmp_path / "r"], capsys
    )
    assert code == 2
    one_line(err, "test")
    assert not (tmp_path / "r").exists()


def test_overrides_are_refused_where_nothing_reads_them(small_data, cv_run, tmp_path, capsys):
    code, err, _ = run(
        [
            "eval",
            "--data",
            small_data,
            "--runs",
            cv_run,
            "--report",
            tmp_path / "r",
            "--train.lr=1",
        ],
        capsys,
    )
    assert code == 2
    one_line(err, "--train.lr=1", "takes no overrides")


# --------------------------------------------------------------------------------- messages


def test_a_full_disk_is_one_line_without_traceback(small_profile, tmp_path, capsys, monkeypatch):
    def full(*_args, **_kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "data"))

    monkeypatch.setattr("sapi_sumo.data.shards.pq.ParquetWriter", full)
    code, err, _ = run(
        ["dataset", "--profile", small_profile, "--data", tmp_path / "data", "--workers", "1"],
        capsys,
    )
    assert code == 1
    one_line(err, tmp_path / "data", "no space left on device")
    assert not list((tmp_path / "data").glob("*/*.parquet"))


def test_a_bug_is_one_line_and_its_traceback_comes_with_v(
    small_profile, tmp_path, capsys, monkeypatch
):
    def broken(_task):
        raise RuntimeError("a bug in the window builder")

    monkeypatch.setattr("sapi_sumo.data.presize.run_samples", broken)
    argv = ["dataset", "--profile", small_profile, "--data", tmp_path / "data", "--workers", "1"]
    code, err, _ = run(argv, capsys)
    assert code == 1
    one_line(err, "internal error", "a bug in the window builder", "-v")
    with pytest.raises(RuntimeError, match="a bug in the window builder"):
        cli(["-v", *map(str, argv)])


def test_a_file_where_a_folder_is_expected(tmp_path, capsys):
    out = tmp_path / "tracks"
    out.write_text("a file\n")
    code, err, _ = run(
        ["simulate", "--scenario", "t_priority", "--runs", "1", "--out", out], capsys
    )
    assert code == 2
    one_line(err, out, "is a file")
    assert out.read_text() == "a file\n"


def test_gzipped_networks_work_for_simulate_and_dataset(tmp_path, capsys):
    import gzip

    from sapi_sumo.sumo.build import build_network

    net = build_network("t_priority")
    gz = tmp_path / "t.net.xml.gz"
    gz.write_bytes(gzip.compress(net.read_bytes()))
    profile = write_profile(tmp_path / "net.toml", {**SMALL, "runs_per_density": 3})
    code, err, _ = run(
        ["dataset", "--profile", profile, "--data", tmp_path / "d", "--net", gz, "--workers", "1"],
        capsys,
    )
    assert code == 0, err
    manifest = json.loads((tmp_path / "d" / "manifest.json").read_text())
    assert manifest["counts"]["total"] > 0
    assert {s["run_id"].split("-")[0] for s in manifest["shards"]} == {"t"}


def test_clean_removes_only_what_sapi_sumo_wrote(small_data, cv_run, tmp_path, capsys):
    root = tmp_path / "checkout"
    shutil.copytree(small_data, root / "data" / "small")
    shutil.copytree(cv_run, root / "runs" / "demo" / "cv")
    mine = foreign_folder(root / "data" / "mine")
    shutil.copytree(cv_run, root / "runs" / "annotated")
    (root / "runs" / "annotated" / "notes.md").write_text("keep me\n")
    code, _err, out = run(["clean", "--root", root], capsys)
    assert code == 0
    assert not (root / "data" / "small").exists() and not (root / "runs" / "demo").exists()
    assert snapshot(root / "data" / "mine") == mine
    assert (root / "runs" / "annotated" / "notes.md").read_text() == "keep me\n"
    assert "kept" in out and "annotated" in out
