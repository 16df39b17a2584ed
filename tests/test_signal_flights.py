"""SIGINT and SIGTERM at random moments of real ``python -m companion sim`` flights (a subprocess each).

Every flight must land, leave ``summary.json`` with the reason, a ``log.jsonl`` that reaches the signal
(its last row within 0.5 s of it) and a video that decodes to the last logged frame, and exit with
130 / 143 without a traceback.  Four flights run in CI; the 20-flight run over every phase is slow.
"""

import random
import signal
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from signal_flights import PHASES, check, fly_and_signal, plan  # noqa: E402


@pytest.mark.parametrize("target, sig", [
    ("TAKEOFF", signal.SIGINT), ("ALIGN", signal.SIGTERM), ("TURN", signal.SIGTERM), ("ALIGN_EXIT", signal.SIGINT),
])
def test_signal_during_a_flight_lands_and_keeps_the_record(tmp_path, target, sig):
    rng = random.Random(f"{target}-{sig.name}-12")
    result = check(fly_and_signal(tmp_path, target, sig, rng))
    assert result["landed"] and result["last_row_gap_s"] < 0.5


@pytest.mark.slow
def test_twenty_signalled_flights_cover_every_phase(tmp_path):
    rng = random.Random(2026)
    results = []
    for target, sig, scenario, realtime in plan(20, 2026):
        results.append(check(fly_and_signal(tmp_path, target, sig, rng, scenario=scenario, realtime=realtime)))
    assert {r["hit"] for r in results} == set(PHASES), [(r["target"], r["hit"]) for r in results]
    assert {r["signal"] for r in results} == {"SIGINT", "SIGTERM"}
