"""`dashvo batch`: runs identical to single `dashvo run`s, on local workers and on a real local
Ray instance, one broken input failing alone, reruns that redo only what is unfinished."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import sigint_as_in_a_terminal

from dashvo.batch.inputs import find_inputs, read_list, run_names
from dashvo.batch.job import RunFlags
from dashvo.batch.results import TIMING_COLUMNS, read_csv_rows
from dashvo.batch.state import config_fingerprint, input_fingerprint
from dashvo.cli.main import main

FRAMES = "30"
SEQUENCES = ("snippet_a", "raw_0005", "seq00_200")
TRAJECTORY_FILES = ("trajectory.tum", "trajectory.kitti", "trajectory.csv", "speed.csv")


@pytest.fixture(scope="module")
def inputs(data_dir, tmp_path_factory) -> list[Path]:
    """Three KITTI sequences and a file that is no video."""
    broken = tmp_path_factory.mktemp("broken") / "broken.mp4"
    broken.write_bytes(b"\x00\x00\x00\x18ftypmp42" + os.urandom(2000))
    return [data_dir / "kitti" / s for s in SEQUENCES] + [broken]


@pytest.fixture(scope="module")
def local_batch(inputs, tmp_path_factory):
    """The batch on 2 local workers: (output folder, exit code, stderr lines)."""
    out = tmp_path_factory.mktemp("local") / "batch"
    code, err = _batch(inputs, out, "--workers", "2")
    return out, code, err


def _batch(inputs, out, *extra) -> tuple[int, list[str]]:
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["batch", *map(str, inputs), "--out", str(out), "--max-frames", FRAMES,
                     "-q", *extra])
    return code, err.getvalue().strip().splitlines()


def _rows(out: Path, drop=TIMING_COLUMNS + ("output",)) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in drop}
            for r in read_csv_rows(out / "batch.csv")]


def test_batch_runs_equal_single_runs_and_a_broken_file_fails_alone(local_batch, inputs,
                                                                     tmp_path):
    out, code, err = local_batch
    assert code == 1
    assert len(err) == 1 and "3 ran" in err[0] and "1 failed of 4" in err[0], err
    rows = read_csv_rows(out / "batch.csv")
    assert [r["name"] for r in rows] == [*SEQUENCES, "broken"]
    assert [r["status"] for r in rows] == ["ok", "ok", "ok", "failed"]
    assert "broken.mp4" in rows[3]["error"] and rows[3]["frames"] == ""
    for seq, row in zip(SEQUENCES, rows):
        assert row["frames"] == FRAMES and row["unit"] == "unit-free"
        assert float(row["path_length"]) > 1 and Path(row["output"]) == out / seq
        single = tmp_path / seq
        assert main(["run", str(inputs[SEQUENCES.index(seq)]), "--out", str(single),
                     "--max-frames", FRAMES, "--quiet"]) == 0
        for name in TRAJECTORY_FILES:
            assert (out / seq / name).read_bytes() == (single / name).read_bytes(), (seq, name)
        assert (sorted(p.name for p in (out / seq).iterdir())
                == sorted(p.name for p in single.iterdir()))
    jsonl = (out / "batch.jsonl").read_text().splitlines()
    assert len(jsonl) == 4 and '"status": "failed"' in jsonl[3]
    assert not (out / "broken").exists()


def test_the_same_batch_on_a_local_ray_instance(local_batch, inputs, tmp_path):
    pytest.importorskip("ray", reason='Ray is an extra: pip install -e ".[test,ray]"')
    out = tmp_path / "ray"
    code, err = _batch(inputs, out, "--ray", "--workers", "2")  # ray.init(num_cpus=2)
    assert code == 1 and len(err) == 1, err
    assert _rows(out) == _rows(local_batch[0])
    for seq in SEQUENCES:
        assert ((out / seq / "trajectory.tum").read_bytes()
                == (local_batch[0] / seq / "trajectory.tum").read_bytes())


def test_a_rerun_skips_complete_runs_and_redoes_a_changed_configuration(local_batch, inputs):
    out = local_batch[0]
    before = {s: (out / s / "trajectory.tum").stat().st_mtime_ns for s in SEQUENCES}
    code, err = _batch(inputs, out, "--workers", "2")
    assert code == 1 and "0 ran, 3 complete before, 1 failed" in err[0], err
    assert [r["status"] for r in read_csv_rows(out / "batch.csv")] == ["skipped"] * 3 + [
        "failed"]
    assert before == {s: (out / s / "trajectory.tum").stat().st_mtime_ns for s in SEQUENCES}
    # other options: every run is redone (the broken file left out: exit 0)
    code, err = _batch(inputs[:1], out, "--workers", "1", "--max-frames", "20")
    assert code == 0 and err == []
    rows = read_csv_rows(out / "batch.csv")
    assert [(r["status"], r["frames"]) for r in rows] == [("ok", "20")]


def _start_batch(inputs, out, workers: str) -> subprocess.Popen:
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.Popen(
        [sys.executable, "-m", "dashvo.cli.main", "batch", *map(str, inputs), "--out",
         str(out), "--max-frames", FRAMES, "--workers", workers, "-q"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=True, preexec_fn=sigint_as_in_a_terminal)


def _wait_until(check, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not check():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "timed out"
        time.sleep(0.1)


def _statuses(out: Path) -> list[str]:
    try:
        return [r["status"] for r in read_csv_rows(out / "batch.csv")]
    except (OSError, KeyError):
        return []


def test_a_batch_killed_half_way_is_continued_by_a_rerun(inputs, tmp_path):
    out = tmp_path / "killed"
    proc = _start_batch(inputs[:3], out, "1")
    _wait_until(lambda: "ok" in _statuses(out), proc)
    os.killpg(proc.pid, signal.SIGKILL)  # the batch and its worker, at once
    proc.wait(timeout=30)
    done = [s for s, st in zip(SEQUENCES, _statuses(out)) if st == "ok"]
    assert 1 <= len(done) < 3, _statuses(out)
    before = {s: (out / s / "trajectory.tum").stat().st_mtime_ns for s in done}
    code, err = _batch(inputs[:3], out, "--workers", "2")
    assert code == 0 and err == []
    expected = ["skipped" if s in done else "ok" for s in SEQUENCES]
    assert _statuses(out) == expected
    assert before == {s: (out / s / "trajectory.tum").stat().st_mtime_ns for s in done}
    assert not list(out.glob("*/.dashvo-staging"))


def test_ctrl_c_stops_the_batch_cleanly(inputs, tmp_path):
    out = tmp_path / "interrupted"
    proc = _start_batch(inputs[:2], out, "1")
    _wait_until(lambda: (out / SEQUENCES[0] / ".dashvo-staging").is_dir(), proc)
    proc.send_signal(signal.SIGINT)  # to the batch's process only; it stops its worker
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip() == "dashvo batch: interrupted", err
    # whichever run was going is interrupted, those after it pending (on a loaded machine the
    # first may end before the signal lands)
    assert _statuses(out) in (["interrupted", "pending"], ["ok", "pending"],
                              ["ok", "interrupted"])
    assert not list(out.glob("*/.dashvo-staging"))


def test_a_list_file_with_a_missing_entry_fails_that_entry(tmp_path, capsys):
    listed = tmp_path / "inputs.txt"
    listed.write_text("# clips\n\nmissing.mp4\n")
    assert read_list(listed) == [tmp_path / "missing.mp4"]
    assert main(["batch", "--list", str(listed), "--out", str(tmp_path / "o"), "-q"]) == 1
    rows = read_csv_rows(tmp_path / "o" / "batch.csv")
    assert [(r["name"], r["status"]) for r in rows] == [("missing", "failed")]
    assert "not found" in rows[0]["error"]
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv, message", [
    ([], "give the inputs"),
    (["nowhere.mp4"], "not found"),
    (["{tmp}"], "holds no videos"),
    (["--ray", "{tmp}/a.mp4"], "not a Ray address"),
    (["{tmp}/a.mp4", "--config", "{tmp}/none.toml"], "not found"),
    (["{tmp}/a.mp4", "--workers", "0"], "--workers"),
])
def test_bad_usage_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    (tmp_path / "a.mp4").write_bytes(b"")
    if argv == ["{tmp}"]:
        (tmp_path / "a.mp4").unlink()
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert main(["batch", *argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "o" / "batch.csv").exists()


def test_inputs_found_in_folders_and_named_uniquely(tmp_path):
    for rel in ("a/clip.mp4", "a/notes.txt", "a/deep/clip.MOV", "a/seq/image_0/000000.png",
                "a/frames/1.png", "b/clip.mp4"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"")
    flat = find_inputs([tmp_path / "a", tmp_path / "b/clip.mp4"])
    assert [p.relative_to(tmp_path).as_posix() for p in flat] == [
        "a/clip.mp4", "a/frames", "a/seq", "b/clip.mp4"]
    deep = find_inputs([tmp_path / "a", tmp_path / "a/clip.mp4"], recursive=True)
    assert [p.relative_to(tmp_path).as_posix() for p in deep] == [
        "a/clip.mp4", "a/deep/clip.MOV", "a/frames", "a/seq"]
    assert run_names(deep + [tmp_path / "b/clip.mp4"]) == [
        "clip", "clip-2", "frames", "seq", "clip-3"]
    assert run_names([tmp_path / "batch.csv.mp4"]) == ["batch.csv-2"]


def test_fingerprints_follow_the_input_and_the_options(tmp_path):
    clip = tmp_path / "clip.mp4"
    clip.write_bytes(b"x" * 10)
    first = input_fingerprint(clip)
    os.utime(clip, ns=(1, 1))
    assert input_fingerprint(clip) != first
    folder = tmp_path / "seq"
    folder.mkdir()
    (folder / "1.png").write_bytes(b"")
    before = input_fingerprint(folder)
    (folder / "2.png").write_bytes(b"")
    assert input_fingerprint(folder) != before
    cfg = {"input": {"max_frames": 0}}
    assert config_fingerprint(RunFlags(), cfg) == config_fingerprint(RunFlags(), cfg)
    assert config_fingerprint(RunFlags(), cfg) != config_fingerprint(
        RunFlags(camera_height=1.65), cfg)
    assert config_fingerprint(RunFlags(), cfg) != config_fingerprint(
        RunFlags(), {"input": {"max_frames": 30}})


def _workers_of(pid: int) -> list[int]:
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return [int(c) for c in children
            if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]


def test_a_worker_that_dies_fails_its_run_alone(inputs, tmp_path):
    out = tmp_path / "crash"
    proc = _start_batch(inputs[:2], out, "1")
    _wait_until(lambda: (out / SEQUENCES[0] / ".dashvo-staging").is_dir(), proc)
    workers = _workers_of(proc.pid)
    assert len(workers) == 1
    os.kill(workers[0], signal.SIGKILL)  # as a decoder's crash would
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    rows = read_csv_rows(out / "batch.csv")
    assert [r["status"] for r in rows] == ["failed", "ok"]
    assert "worker process running it died (signal 9)" in rows[0]["error"]


def test_a_batch_fuses_each_run_with_its_gps(data_dir, tmp_path):
    """`--fuse gps` on a GoPro clip: the run's own GPS (auto) is fused into trajectory_fused.*,
    as `dashvo run --fuse gps` does; a KITTI sequence without GPS warns and keeps the VO."""
    import json

    out = tmp_path / "fused"
    code, err = _batch([data_dir / "gopro/max-heromode.mp4", data_dir / "kitti/snippet_a"],
                       out, "--workers", "1", "--fuse", "gps", "--max-frames", "400")
    assert code == 0 and err == []  # the whole clip (315 frames): 5 s of a walk hardly moves
    gopro = json.loads((out / "max-heromode" / "summary.json").read_text())
    assert gopro["fusion"]["status"] == "fused"
    assert (out / "max-heromode" / "trajectory_fused.tum").is_file()
    kitti = json.loads((out / "snippet_a" / "summary.json").read_text())
    assert kitti["fusion"]["status"] != "fused"
    assert not (out / "snippet_a" / "trajectory_fused.tum").exists()
    assert any("fus" in w for w in kitti["warnings"])


def test_an_unreachable_ray_address_fails_fast_with_a_clear_error(inputs, tmp_path):
    """Nothing listens at the address: a one-line error and exit 2 within seconds, not
    ray.init's minutes of retries; the output folder is not made."""
    import socket

    pytest.importorskip("ray", reason='Ray is an extra: pip install -e ".[test,ray]"')
    with socket.socket() as s:  # a port that was free a moment ago
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "ray"
    start = time.monotonic()
    code, err = _batch(inputs[:1], out, "--ray", f"127.0.0.1:{port}")
    assert code == 2 and len(err) == 1 and f"cannot reach Ray at 127.0.0.1:{port}" in err[0]
    assert time.monotonic() - start < 30
    assert not out.exists()


def test_ray_addresses_are_parsed_and_a_silent_host_times_out():
    from dashvo.batch.ray_pool import check_reachable, host_port
    from dashvo.errors import DashvoError

    assert host_port("10.0.0.5:6379") == ("10.0.0.5", 6379)
    assert host_port("ray://head.example:10001") == ("head.example", 10001)
    assert host_port("ray://head.example") == ("head.example", 10001)
    assert host_port("[::1]:6379") == ("::1", 6379)
    for bad in ("head", "head:port", ":6379", "head:0"):
        with pytest.raises(DashvoError, match="is not HOST:PORT"):
            host_port(bad)
    start = time.monotonic()
    with pytest.raises(DashvoError, match="cannot reach Ray at 192.0.2.1:6379"):
        check_reachable("192.0.2.1:6379", timeout=0.5)  # TEST-NET-1: nothing answers
    assert time.monotonic() - start < 10
