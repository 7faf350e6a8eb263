"""Kill tests: SIGTERM / SIGINT to ``evaluate --workers 2`` and ``gt-info`` end the command cleanly
(exit 143 / 130, one line, no traceback), leave no process of its group alive (so a capturing caller
does not hang on inherited pipes) and no half-written output; a closed stdout exits quietly."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from hipose_bop.results import load_bop19_csv, save_bop19_csv_atomic

from .conftest import TEST_DATA, changed, snapshot

SCENE = "lmo/test/000002"
N_IMAGES = 4
N_ESTIMATES = 30  # per image, with inst_count 30: enough declared work for the evaluator to start 2 workers


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    return env


def _cli(*args: str | os.PathLike[str]) -> list[str]:
    return [sys.executable, "-m", "hipose_bop", *[str(a) for a in args]]


def _group_pids(pgid: int) -> list[int]:
    """PIDs of live (non-zombie) processes in process group ``pgid`` (Linux /proc)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            pids.append(int(entry.name))
    return pids


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def _wait_for(condition: Callable[[], bool], proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"command ended (rc {proc.returncode}) before it could be signalled:\n{err.decode()[-2000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("condition never met")
        time.sleep(0.02)


def _finish(proc: subprocess.Popen, sig: signal.Signals, group: bool) -> tuple[int, str]:
    """Send ``sig`` and collect the result; the pipes must close within 60 s (no orphan holds them)."""
    if group:
        os.killpg(proc.pid, sig)  # what Ctrl-C in a terminal does
    else:
        proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("the caller hung: some process still holds the pipes")
    deadline = time.monotonic() + 10
    while _group_pids(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = _group_pids(proc.pid)
    if left:
        os.killpg(proc.pid, signal.SIGKILL)
    assert not left, f"orphaned processes {left}"
    return proc.returncode, err.decode()


@pytest.fixture()
def multi_image_lmo(tmp_path: Path) -> tuple[Path, Path]:
    """The real frame copied as images 3..3+N-1 (a target of 30 cans on each) and a results CSV with
    30 shifted can estimates per image."""
    root = tmp_path / "root"
    shutil.copytree(TEST_DATA / "lmo_real_frame", root)
    scene = root / SCENE
    ids = list(range(3, 3 + N_IMAGES))
    for im in ids[1:]:
        for sub in ("depth", "rgb"):
            shutil.copy(scene / sub / "000003.png", scene / sub / f"{im:06d}.png")
    for name in ("scene_gt.json", "scene_camera.json"):
        data = json.loads((scene / name).read_text())
        (scene / name).write_text(json.dumps({str(i): data["3"] for i in ids}))
    (root / "lmo/test_targets_bop19.json").write_text(json.dumps(
        [{"im_id": i, "inst_count": N_ESTIMATES, "obj_id": 5, "scene_id": 2} for i in ids]))
    can = next(e for e in load_bop19_csv(TEST_DATA / "lmo_test_gt_bop19.csv")
               if (e.scene_id, e.im_id, e.obj_id) == (2, 3, 5))
    rows = [type(can)(2, i, 5, 1.0 - k / 100, can.R, can.t_mm + [k, 0.0, 0.0], 1.0)
            for i in ids for k in range(N_ESTIMATES)]
    csv = save_bop19_csv_atomic(tmp_path / "gt_lmo-test.csv", rows)
    return root, csv


@pytest.mark.parametrize(("sig", "group", "rc"), [(signal.SIGTERM, False, 143), (signal.SIGINT, True, 130)],
                         ids=["sigterm", "sigint_group"])
def test_signal_during_evaluate_with_workers(sig: signal.Signals, group: bool, rc: int,
                                             multi_image_lmo: tuple[Path, Path], tmp_path: Path) -> None:
    root, csv = multi_image_lmo
    out = tmp_path / "ev"
    proc = subprocess.Popen(_cli("evaluate", csv, "--datasets-root", root, "--workers", "2", "--quiet", "--out", out),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, env=_env())
    # Signal once both spawn workers exist (plus the resource tracker), i.e. mid-evaluation.
    _wait_for(lambda: len(_children(proc.pid)) >= 3, proc)
    code, err = _finish(proc, sig, group)
    assert code == rc, err
    assert "Traceback" not in err and f"interrupted by {sig.name}" in err, err
    assert not (out / "scores_bop19.json").exists()
    leftovers = [p for p in out.rglob("*") if ".tmp" in p.name] if out.exists() else []
    assert leftovers == []


def test_sigterm_during_gt_info_keeps_the_old_scene(demo_root: Path) -> None:
    scene = demo_root / "demo/test/000000"
    # 12 images (copies) so that the scene takes a while.
    for name in ("scene_gt.json", "scene_camera.json", "scene_gt_info.json"):
        data = json.loads((scene / name).read_text())
        (scene / name).write_text(json.dumps({str(i): data[str(i % 2)] for i in range(12)}))
    for i in range(2, 12):
        for sub in ("depth", "rgb"):
            ext = next((scene / sub).glob(f"{i % 2:06d}.*")).suffix
            shutil.copy(scene / sub / f"{i % 2:06d}{ext}", scene / sub / f"{i:06d}{ext}")
    before = snapshot(demo_root)
    proc = subprocess.Popen(_cli("gt-info", "--datasets-root", demo_root, "--dataset", "demo", "--split", "test",
                                 "--quiet"), stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            env=_env())
    stage = scene / f".mask.stage{proc.pid}"
    _wait_for(lambda: stage.is_dir() and any(stage.iterdir()), proc)
    code, err = _finish(proc, signal.SIGTERM, False)
    assert code == 143 and "Traceback" not in err, err
    assert changed(before, snapshot(demo_root)) == []


def test_closed_stdout_exits_quietly(tmp_path: Path) -> None:
    csv = save_bop19_csv_atomic(tmp_path / "gt_lmo-test.csv", load_bop19_csv(TEST_DATA / "lmo_test_gt_bop19.csv"))
    proc = subprocess.Popen(_cli("check-submission", *([csv] * 2000)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=_env())
    assert proc.stdout is not None
    proc.stdout.read(10)
    proc.stdout.close()  # the reader goes away, as `| head -c 10` does
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141, err.decode()
    assert err.decode().strip() == ""


def test_signal_taken_by_another_thread_while_spawning_is_deferred() -> None:
    """A SIGINT taken by a thread that does not block it (torch's, say) must not raise inside the
    spawning block (it would cut a worker's start-up data short), only right after it. Run in a fresh
    interpreter with Python's default SIGINT handler set: the test process may have inherited SIGINT
    ignored (a background job of a non-interactive shell), and then no signal would be seen at all."""
    script = (
        "import signal, threading, time\n"
        "from hipose_bop.eval.workers import sigint_ignored_in_children as _sigint_ignored_in_children\n"
        # A process started with SIGINT ignored (a background job of a non-interactive shell, as in
        # CI) keeps it ignored and Python installs no handler: set the interactive default.
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "go = threading.Event()\n"
        "def kill_when_told():\n"
        "    go.wait()\n"
        "    # directed at this thread, which does not block SIGINT: handled before join() returns\n"
        "    signal.pthread_kill(threading.get_ident(), signal.SIGINT)\n"
        "other = threading.Thread(target=kill_when_told)\n"
        "other.start()\n"
        "outcome = 'lost'\n"
        "try:\n"
        "    with _sigint_ignored_in_children():\n"
        "        try:\n"
        "            go.set()\n"
        "            other.join()\n"
        "            for _ in range(10_000):\n"
        "                time.sleep(0)\n"
        "        except KeyboardInterrupt:\n"
        "            outcome = 'inside'\n"
        "            raise\n"
        "except KeyboardInterrupt:\n"
        "    outcome = 'after' if outcome == 'lost' else outcome\n"
        "print(outcome, signal.getsignal(signal.SIGINT) is signal.default_int_handler)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, env=_env())
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["after", "True"], out.stdout


def test_workers_start_with_sigint_blocked_even_when_the_tracker_starts_first() -> None:
    """Starting multiprocessing's resource tracker unblocks SIGINT in the calling thread when it is
    done; inside the spawning block that would let every worker spawned after it start with SIGINT
    deliverable. Checked in a fresh interpreter, where the tracker is not running yet."""
    script = (
        "import signal, multiprocessing as mp\n"
        "from hipose_bop.eval.workers import sigint_ignored_in_children as _sigint_ignored_in_children\n"
        "with _sigint_ignored_in_children():\n"
        "    mp.get_context('spawn').Process(target=print).start()  # starts the tracker if needed\n"
        "    print(signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, set()))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, env=_env())
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[0] == "True", out.stdout
