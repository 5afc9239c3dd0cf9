"""``vimocap batch``: many sessions on Dask (vimocap.batch).

One batch of two small synthetic sessions plus two broken ones runs on a LocalCluster of 2
workers; the worker tracking the first session is killed (SIGKILL) right after that session's
first checkpoint. The tests check that batch's results against a direct process_session run
(bit for bit), the failure records, the retry, and that every file left is complete; then a CLI
re-run (default local cluster) skips the finished session and resumes an interrupted one.
"""

from __future__ import annotations

import concurrent.futures
import json
import os
import shutil
import signal
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dask.distributed")

from vimocap.batch import BATCH_FILE, LOCK_FILE, local_cluster, plan_batch, run_batch  # noqa: E402
from vimocap.pipeline import SUMMARY_FILE, PipelineConfig, finished, process_session  # noqa: E402
from vimocap.results.format import RESULT_FILE, load_result  # noqa: E402
from vimocap.stages.track import FirstPoseConfig, TrackConfig, track_session  # noqa: E402
from vimocap.tracking.annealing import AnnealingConfig  # noqa: E402
from vimocap.tracking.config import TrackerConfig  # noqa: E402
from vimocap.session.inputs import InputConfig  # noqa: E402

# edges=None: no chamfer term. OpenCV 5.1's cv2.distanceTransform(DIST_MASK_PRECISE), which makes the
# edge-distance maps, is not deterministic (a few pixels differ by an ulp from call to call), and that
# makes two runs of the same session differ by ~1e-11 in the poses: bit-for-bit checks need it off.
CONFIG = PipelineConfig(
    modes=("hybrid",),
    track=TrackConfig(
        tracker=TrackerConfig(annealing=AnnealingConfig(particles=40, layers=3)),
        first_pose=FirstPoseConfig(refine=2, restarts=1),
        checkpoint_every=10,
        inputs=InputConfig(working_width=80, step=4, edges=None),
    ),
)
CLI_TRACK = ["--particles", "40", "--layers", "3", "--init-refine", "2", "--init-restarts", "1",
             "--checkpoint-every", "10",
             "--width", "80", "--step", "4", "--edges", "none"]
NAMES = ("walk1", "walk2")


@pytest.fixture(scope="module")
def sources(tmp_path_factory) -> dict[str, Path]:
    from vimocap.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("sources")
    out = {}
    for seed, name in enumerate(NAMES, start=1):
        synthesize(SynthConfig(body="capsules", duration=3.0, width=320, height=180, cameras=2, seed=seed), root / name,
                   progress=False)
        out[name] = root / name
    return out


@pytest.fixture(scope="module")
def reference(sources, tmp_path_factory) -> Path:
    """walk1 through process_session directly, in this process."""
    root = tmp_path_factory.mktemp("direct")
    shutil.copytree(sources["walk1"], root / "walk1")
    process_session(root / "walk1", root / "out", CONFIG)
    return root / "out"


def _arrays(out: Path, mode: str = "hybrid") -> dict[str, np.ndarray]:
    return load_result(out / f"result-{mode}").arrays


def _assert_same_arrays(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        assert np.array_equal(a[k], b[k]), k
    assert a["poses"].tobytes() == b["poses"].tobytes()


def _processing_worker(client, name: str) -> str | None:
    for addr, keys in client.processing().items():
        if any(f"-{name}-" in str(k) for k in keys):
            return addr
    return None


@pytest.fixture(scope="module")
def killed_batch(sources, tmp_path_factory) -> dict:
    """The batch [walk1, walk2, not-a-session, corrupt] on 2 workers; walk1's worker killed once."""
    from dask.distributed import Client

    root = tmp_path_factory.mktemp("batch")
    sessions = []
    for name in NAMES:
        shutil.copytree(sources[name], root / "sessions" / name)
        sessions.append(root / "sessions" / name)
    (root / "sessions" / "notasession").mkdir()
    (root / "sessions" / "notasession" / "readme.txt").write_text("no session here\n")
    (root / "sessions" / "corrupt").mkdir()
    (root / "sessions" / "corrupt" / "session.toml").write_text('format = "vimocap.session\nname = [\n')
    sessions += [root / "sessions" / "notasession", root / "sessions" / "corrupt"]
    out = root / "out"
    watched = out / "walk1" / "result-hybrid"
    kill = {}
    cluster = local_cluster(2)
    try:
        with Client(cluster) as client, concurrent.futures.ThreadPoolExecutor(1) as pool:
            kill["env"] = client.run(lambda: {v: os.environ.get(v) for v in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")})
            fut = pool.submit(run_batch, sessions, out, CONFIG, scheduler=cluster.scheduler_address)
            # generous: on a loaded 2-core machine walk1's sync and calibration alone can take minutes
            deadline = time.monotonic() + 900
            while not fut.done() and time.monotonic() < deadline and "pid" not in kill:
                if (watched / RESULT_FILE).is_file() and not load_result(watched).complete:
                    addr = _processing_worker(client, "walk1")
                    if addr is not None:
                        pid = client.run(os.getpid, workers=[addr])[addr]
                        assert pid != os.getpid()
                        kill.update(pid=pid, frames=load_result(watched).frames)
                        os.kill(pid, signal.SIGKILL)
                time.sleep(0.02)
            doc = fut.result(timeout=300)
    finally:
        cluster.close()
    return {"doc": doc, "out": out, "kill": kill, "sessions": sessions}


def _cli(argv: list[str]) -> int:
    """``vimocap batch ...`` through its argparse subcommand, as vimocap.cli.main runs it."""
    import argparse

    from vimocap.cli import batch as batch_cli

    parser = argparse.ArgumentParser(prog="vimocap")
    batch_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return int(args.func(args))


def _record(doc: dict, name: str) -> dict:
    (rec,) = [r for r in doc["sessions"] if r["name"] == name]
    return rec


# ---------------------------------------------------------------------------------------------- planning
def test_plan_rejects_two_sessions_of_the_same_name(tmp_path):
    (tmp_path / "a" / "s").mkdir(parents=True)
    (tmp_path / "b" / "s").mkdir(parents=True)
    with pytest.raises(ValueError, match="same folder name 's'"):
        plan_batch([tmp_path / "a" / "s", tmp_path / "b" / "s"], tmp_path / "out")
    with pytest.raises(ValueError, match="same folder name"):
        run_batch([tmp_path / "a" / "s", tmp_path / "b" / "s"], tmp_path / "out", CONFIG)
    assert not (tmp_path / "out").exists()  # nothing started
    plan = plan_batch([tmp_path / "a" / "s"], tmp_path / "out")
    assert plan == [((tmp_path / "a" / "s").resolve(), (tmp_path / "out" / "s").resolve())]


@pytest.mark.parametrize("kwargs, match", [({"workers": 0}, "workers"), ({"retries": -1}, "retries"),
                                           ({"config": "hybrid"}, "config")])
def test_run_batch_validates_arguments(tmp_path, kwargs, match):
    kwargs = {"config": CONFIG, **kwargs}
    with pytest.raises(ValueError, match=match):
        run_batch([tmp_path / "s"], tmp_path / "out", **kwargs)
    with pytest.raises(ValueError, match="sessions"):
        run_batch(str(tmp_path / "s"), tmp_path / "out", CONFIG)


# ---------------------------------------------------------------------------------------------- the batch
def test_batch_equals_direct_run_bit_for_bit(killed_batch, reference):
    out = killed_batch["out"]
    _assert_same_arrays(_arrays(out / "walk1"), _arrays(reference))
    direct = json.loads((reference / SUMMARY_FILE).read_text())
    batch = json.loads((out / "walk1" / SUMMARY_FILE).read_text())
    assert batch["results"]["hybrid"]["mpjpe_mm"] == direct["results"]["hybrid"]["mpjpe_mm"]
    assert batch["sync"] == direct["sync"]


def test_failing_sessions_are_reported_and_do_not_stop_the_others(killed_batch):
    doc, out = killed_batch["doc"], killed_batch["out"]
    assert doc["counts"] == {"ok": 2, "failed": 2, "skipped": 0, "pending": 0}
    assert doc["complete"] is True
    assert json.loads((out / BATCH_FILE).read_text()) == doc
    assert [r["name"] for r in doc["sessions"]] == ["walk1", "walk2", "notasession", "corrupt"]
    bad, corrupt = _record(doc, "notasession"), _record(doc, "corrupt")
    assert bad["status"] == "failed" and "session.toml" in bad["error"] and "not found" in bad["error"]
    assert corrupt["status"] == "failed" and "not valid TOML" in corrupt["error"]
    assert corrupt["error_type"] == "ValueError" and "Traceback" in corrupt["traceback"]
    for name in NAMES:
        rec = _record(doc, name)
        assert rec["status"] == "ok" and rec["error"] is None and rec["seconds"] > 0
        hybrid = rec["results"]["hybrid"]
        assert hybrid["complete"] is True and hybrid["frames"] > 20 and hybrid["mpjpe_mm"] > 0
        assert set(rec["stages"]) == {"sync", "detect", "calibrate", "track-hybrid"}
        assert rec["stages"]["detect"] == 0.0  # the sessions name their masks: nothing detected
        assert finished(out / name, CONFIG.modes)


def test_workers_have_capped_threads(killed_batch):
    envs = killed_batch["kill"]["env"]
    assert len(envs) == 2
    assert all(e == {"OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"} for e in envs.values())


def test_killed_worker_session_is_retried_and_resumed(killed_batch, reference):
    kill, doc, out = killed_batch["kill"], killed_batch["doc"], killed_batch["out"]
    assert "pid" in kill, "the batch ended before walk1's first checkpoint was seen"
    rec = _record(doc, "walk1")
    assert rec["status"] == "ok"
    assert not rec["worker"].endswith(f":{kill['pid']}")  # ran again on another (or a restarted) worker
    assert rec["resumed"] == ["hybrid"]  # from the checkpoint the killed worker left
    assert 0 < kill["frames"] < rec["results"]["hybrid"]["frames"]
    _assert_same_arrays(_arrays(out / "walk1"), _arrays(reference))


def test_no_file_is_half_written(killed_batch):
    out = killed_batch["out"]
    results = list(out.glob("*/result-*"))
    assert len(results) == 2
    for r in results:
        res = load_result(r)  # result.toml, result.npz and model.toml all readable
        assert res.complete and res.poses.shape[0] == res.frames
        json.loads((r / "evaluation.json").read_text())
    for p in out.rglob("*"):
        assert not p.name.endswith(".tmp"), p
        if p.suffix == ".json":
            json.loads(p.read_text())
    assert (out / "walk1" / LOCK_FILE).is_file()


def test_a_session_that_kills_its_workers_too_often_is_reported(sources, tmp_path):
    from dask.distributed import Client

    shutil.copytree(sources["walk1"], tmp_path / "walk1")
    cluster = local_cluster(1, allowed_failures=0)  # the first death is one too many
    killed = []
    try:
        with Client(cluster) as client, concurrent.futures.ThreadPoolExecutor(1) as pool:
            fut = pool.submit(run_batch, [tmp_path / "walk1"], tmp_path / "out", CONFIG, scheduler=cluster)
            deadline = time.monotonic() + 120
            while not fut.done() and time.monotonic() < deadline and not killed:
                addr = _processing_worker(client, "walk1")
                if addr is not None:
                    killed.append(client.run(os.getpid, workers=[addr])[addr])
                    os.kill(killed[0], signal.SIGKILL)
                time.sleep(0.02)
            doc = fut.result(timeout=120)
    finally:
        cluster.close()
    assert killed
    (rec,) = doc["sessions"]
    assert rec["status"] == "failed" and rec["error_type"] == "KilledWorker", rec
    assert "walk1" in rec["error"]
    assert doc["counts"]["failed"] == 1 and json.loads((tmp_path / "out" / BATCH_FILE).read_text()) == doc
    for p in (tmp_path / "out").rglob("*.json"):
        json.loads(p.read_text())


# ---------------------------------------------------------------------------------------------- re-run
def test_cli_rerun_skips_finished_and_resumes_interrupted(killed_batch, capsys):
    out, sessions = killed_batch["out"], killed_batch["sessions"]
    before = _arrays(out / "walk2")
    # interrupt walk2: its outputs gone, then a tracking run stopped after 5 frames (a checkpoint)
    shutil.rmtree(out / "walk2")
    track_session(sessions[1], out / "walk2" / "result-hybrid", CONFIG.track.with_mode("hybrid"),
                  stop_after=5)
    assert not finished(out / "walk2", CONFIG.modes)
    mtime = (out / "walk1" / "result-hybrid" / RESULT_FILE).stat().st_mtime_ns
    argv = ["batch", *map(str, sessions[:3]), "--out", str(out), "--workers", "1", "--json", *CLI_TRACK]
    rc = _cli(argv)
    doc = json.loads(capsys.readouterr().out)
    assert rc == 1  # notasession failed again
    assert [r["status"] for r in doc["sessions"]] == ["skipped", "ok", "failed"]
    assert doc["sessions"][0]["results"]["hybrid"]["frames"] == _record(killed_batch["doc"], "walk1")["results"][
        "hybrid"]["frames"]
    assert doc["sessions"][1]["resumed"] == ["hybrid"]
    assert (out / "walk1" / "result-hybrid" / RESULT_FILE).stat().st_mtime_ns == mtime  # untouched
    _assert_same_arrays(_arrays(out / "walk2"), before)
    assert json.loads((out / BATCH_FILE).read_text()) == doc

    # all finished now: nothing to run, no cluster started
    rc = _cli(["batch", *map(str, sessions[:2]), "--out", str(out), *CLI_TRACK])
    text = capsys.readouterr().out
    assert rc == 0 and "walk1: skipped" in text and "2 skipped, 0 failed" in text


def test_cli_duplicate_names_is_a_usage_error(tmp_path):
    (tmp_path / "a" / "s").mkdir(parents=True)
    (tmp_path / "b" / "s").mkdir(parents=True)
    with pytest.raises(ValueError, match="same folder name"):  # vimocap.cli.main: exit code 2
        _cli(["batch", str(tmp_path / "a" / "s"), str(tmp_path / "b" / "s"), "--out", str(tmp_path / "o")])
