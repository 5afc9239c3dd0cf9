"""``vimocap.precompile``: the kernel groups compiled ahead of the stages reach every kernel the
calibration and tracking call, with the same signatures (else the stages would compile again on
their first calls), and the markers, shapes and errors behave."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from vimocap import precompile as pc

# Runs the demo's honest path on a tiny session. process_session's waits for the kernels are
# replaced by the groups run in this very process, after which every numba compile (or cache
# load: a signature the groups had not made) is recorded: the calibration after the calibration's
# groups alone, the heading pass, the hybrid and video tracks with the mesh, their evaluation and
# the report after all of them.
PROBE = textwrap.dedent('''
    import dataclasses, json, sys
    from numba.core import event

    seen = []
    armed = [False]

    class Listener(event.Listener):
        def on_start(self, ev):
            pass

        def on_end(self, ev):
            d = ev.data["dispatcher"]
            if armed[0] and d.py_func.__module__.startswith("vimocap."):  # numba's own overloads compile inside
                seen.append(f"{d.py_func.__module__}.{d.py_func.__qualname__} {ev.data.get('args')}")

    event.register("numba:compile", Listener())

    def groups_here(shapes, groups=None, progress=False):
        from vimocap.precompile import GROUPS, groups_for

        armed[0] = False  # the groups' own compiles are not the stages'
        for name in (groups_for(shapes) if groups is None else groups):
            GROUPS[name][0]()
        armed[0] = True

    if __name__ == "__main__":
        import vimocap.demo
        import vimocap.pipeline
        from vimocap.demo import DemoConfig, run_demo
        from vimocap.session.inputs import InputConfig
        from vimocap.stages.track import TrackConfig
        from vimocap.tracking.annealing import AnnealingConfig
        from vimocap.tracking.config import RefinementConfig, TrackerConfig

        vimocap.pipeline.wait_precompiled = groups_here
        vimocap.pipeline.start_precompile = vimocap.demo.start_precompile = lambda *a, **k: None
        track = TrackConfig(tracker=TrackerConfig(shape="mesh", annealing=AnnealingConfig(particles=24, layers=2),
                                                  refine=RefinementConfig(particles=10, layers=2)),
                            inputs=InputConfig(step=2))
        cfg = DemoConfig(duration=2.0, cameras=3, width=320, height=180, fps=25.0, max_offset=0.3,
                         modes=("hybrid", "video"), track=track)
        run_demo(sys.argv[1], cfg, progress=False)
        print(json.dumps({"armed": armed[0], "compiled": seen}))
''')


def _mediapipe_or_skip():
    from vimocap.perception.mediapipe_pose import DetectorUnavailable
    from vimocap.stages.detect import resolve_detector

    try:
        resolve_detector("mediapipe")
    except DetectorUnavailable as exc:
        pytest.skip(f"the demo's honest path detects with MediaPipe, not installed here: {exc}")


def test_the_stages_compile_nothing_after_the_groups(tmp_path):
    _mediapipe_or_skip()
    script = tmp_path / "probe.py"
    script.write_text(PROBE, encoding="utf-8")
    # the test process's numba cache (vimocap._runtime set it on import): what earlier tests
    # compiled loads from there, so this costs a tiny demo, not a fresh compile of everything
    env = dict(os.environ)
    run = subprocess.run([sys.executable, str(script), str(tmp_path / "demo")], capture_output=True, text=True,
                         env=env, timeout=1500)
    assert run.returncode == 0, run.stderr[-4000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["armed"], "process_session never waited for the kernels before its calibration"
    assert report["compiled"] == [], ("kernels the precompile groups do not reach with these signatures:\n"
                                      + "\n".join(report["compiled"]))


def test_groups_by_shape():
    mesh, caps = set(pc.groups_for("mesh")), set(pc.groups_for(("capsules",)))
    assert set(pc.groups_for()) == mesh | caps == set(pc.GROUPS)
    # the IMUs' kernels serve both shapes; the mesh tracker draws no capsules (only the heading
    # search does, which asks for its groups itself)
    assert mesh & caps == {"inertial"} and "capsules" in caps and set(pc.CALIBRATION_GROUPS) <= caps
    assert not any(g.startswith("capsules") for g in mesh) and not any(g.startswith("mesh") for g in caps)
    with pytest.raises(ValueError, match="spheres"):
        pc.groups_for(("mesh", "spheres"))


def test_markers_say_what_is_compiled(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(pc, "cache_folder", lambda: tmp_path)
    monkeypatch.setattr(pc, "_run_group", lambda job: (calls.append(job[0]), (job[0], 0.5, None))[1])
    monkeypatch.setattr(pc, "_pool", lambda n: _InlinePool())
    assert not pc.is_precompiled("capsules")
    rep = pc.precompile_kernels("capsules", jobs=2)
    assert sorted(rep.groups) == sorted(calls) == sorted(pc.groups_for("capsules")) and rep.skipped is None
    assert pc.is_precompiled("capsules") and not pc.is_precompiled("mesh")
    calls.clear()
    # only what the mesh adds compiles next; then nothing
    pc.precompile_kernels("mesh")
    assert sorted(calls) == sorted(set(pc.groups_for("mesh")) - set(pc.groups_for("capsules")))
    calls.clear()
    again = pc.precompile_kernels()
    assert calls == [] and "already compiled" in again.skipped
    pc.precompile_kernels("capsules", force=True)
    assert sorted(calls) == sorted(pc.groups_for("capsules"))
    with pytest.raises(ValueError, match="jobs"):
        pc.precompile_kernels(force=True, jobs=0)


def test_a_failing_group_is_named_and_not_marked(tmp_path, monkeypatch):
    def run(job):
        return job[0], 0.1, "FloatingPointError: boom" if job[0] == "inertial" else None

    monkeypatch.setattr(pc, "cache_folder", lambda: tmp_path)
    monkeypatch.setattr(pc, "_run_group", run)
    monkeypatch.setattr(pc, "_pool", lambda n: _InlinePool())
    with pytest.raises(RuntimeError, match="'inertial' failed: FloatingPointError: boom"):
        pc.precompile_kernels("mesh")
    assert not pc._marker(tmp_path, "inertial").exists()
    # the stages log it and go on, compiling on their first calls
    pc.wait_precompiled("mesh")


def test_a_stage_waits_for_its_own_groups(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(pc, "cache_folder", lambda: tmp_path)
    monkeypatch.setattr(pc, "_run_group", lambda job: (calls.append(job[0]), (job[0], 0.5, None))[1])
    monkeypatch.setattr(pc, "_pool", lambda n: _InlinePool())
    # the heading search's groups, whatever the tracker's shape (the mesh tracker itself draws no capsules)
    pc.wait_precompiled("mesh", groups=pc.CALIBRATION_GROUPS)
    assert sorted(calls) == sorted(pc.CALIBRATION_GROUPS)
    pc.wait_precompiled("mesh")
    assert sorted(calls) == sorted(set(pc.groups_for("mesh")) | set(pc.CALIBRATION_GROUPS))  # the rest, each once
    with pytest.raises(ValueError, match="groups: expected one of"):
        pc.wait_precompiled("mesh", groups=("spheres",))
    # the calibration's groups that a shape compiles are the first the workers take
    for shape in pc.SHAPES:
        first = pc.groups_for(shape)
        mine = [g for g in pc.CALIBRATION_GROUPS if g in first]
        assert mine and sorted(first[:len(mine)]) == sorted(mine), (shape, first)


def test_a_stage_does_not_wait_for_a_background_compile_of_other_groups(tmp_path, monkeypatch):
    """The heading search on a mesh session without keypoints asks for the capsules, which the
    mesh's background compile does not make: it compiles them at once instead of waiting for the
    background to finish the mesh's groups."""
    import concurrent.futures as cf
    import threading

    calls = []
    monkeypatch.setattr(pc, "cache_folder", lambda: tmp_path)
    monkeypatch.setattr(pc, "_run_group", lambda job: (calls.append(job[0]), (job[0], 0.5, None))[1])
    monkeypatch.setattr(pc, "_pool", lambda n: _InlinePool())
    never = cf.Future()  # a background compile of the mesh's groups that does not finish here
    monkeypatch.setitem(pc._BACKGROUND, tuple(sorted(pc.groups_for("mesh"))), never)
    done = threading.Event()
    worker = threading.Thread(target=lambda: (pc.wait_precompiled("mesh", groups=("capsules",)), done.set()),
                              daemon=True)
    worker.start()
    worker.join(timeout=30)
    assert done.is_set(), "waited for a background compile that does not make the capsules"
    assert calls == ["capsules"]
    # a group that background compile makes is waited for (here: until it is marked)
    done.clear()
    worker = threading.Thread(target=lambda: (pc.wait_precompiled("mesh", groups=("mesh_full",)), done.set()),
                              daemon=True)
    worker.start()
    worker.join(timeout=1.0)
    assert not done.is_set()
    pc._marker(tmp_path, "mesh_full").parent.mkdir(parents=True, exist_ok=True)
    pc._marker(tmp_path, "mesh_full").write_text("1 s\n", encoding="utf-8")
    worker.join(timeout=30)
    assert done.is_set() and calls == ["capsules"]


def test_no_cache_folder_no_precompile(monkeypatch):
    monkeypatch.setattr(pc, "cache_folder", lambda: None)
    assert "no cache folder" in pc.precompile_kernels().skipped
    assert not pc.is_precompiled()


class _InlinePool:
    """A worker pool stand-in that runs each job in this process, in order."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def imap_unordered(self, fn, jobs):
        return map(fn, jobs)
