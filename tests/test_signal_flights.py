"""SIGINT and SIGTERM at random moments of real ``python -m companion sim`` flights (a subprocess each).

Every flight must land, leave ``summary.json`` with the reason, a ``log.jsonl`` that reaches the signal
(its last row within 0.5 s of it) and a video that decodes to the last logged frame, and exit with
130 / 143 without a traceback.  Four flights run here; the 20-flight run over every phase (the figures of
issue 12) is ``PYTHONPATH=. python tests/signal_flights.py --flights 20 --seed 2026``.
"""

import random
import signal
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from signal_flights import check, fly_and_signal  # noqa: E402


@pytest.mark.parametrize("target, sig", [
    ("TAKEOFF", signal.SIGINT), ("ALIGN", signal.SIGTERM), ("TURN", signal.SIGTERM), ("ALIGN_EXIT", signal.SIGINT),
])
def test_signal_during_a_flight_lands_and_keeps_the_record(tmp_path, target, sig):
    rng = random.Random(f"{target}-{sig.name}-12")
    result = check(fly_and_signal(tmp_path, target, sig, rng))
    assert result["landed"] and result["last_row_gap_s"] < 0.5


@pytest.mark.slow
def test_sigterm_to_a_sweep_parent_lands_every_flight_under_way(tmp_path):
    """``kill PARENT`` of ``companion sim --jobs 2``: the parent passes the signal to its workers, each
    lands its flight and writes its record, the sweep reports what it has and exits with 143."""
    import json
    import os
    import subprocess
    import time

    out = tmp_path / "sweep"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]),
           "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([sys.executable, "-m", "companion", "sim", "--scenario", "paper", "--jobs", "2",
                             "--no-video", "--out", str(out)], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end and proc.poll() is None:  # both workers flying
            logs = list(out.glob("*/log.jsonl"))
            if len(logs) >= 2 and all(p.stat().st_size > 2000 for p in logs):
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 143, err[-500:]
    assert "Traceback" not in err
    started = sorted(p.parent for p in out.glob("*/log.jsonl"))
    assert len(started) >= 2
    for folder in started:
        s = json.loads((folder / "summary.json").read_text())
        assert s["landed"] is True and s["ended"] in ("cancelled", "completed", "failed"), s
    assert len(started) < 6  # the flights not started yet were dropped
