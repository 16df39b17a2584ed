"""`companion sim` names what the flight folder really holds (no video with --no-video)."""

from __future__ import annotations

from companion.commands.sim import _print_summary, _written


def test_the_summary_names_only_the_outputs_written(tmp_path, capsys):
    for name in ("log.jsonl", "plots.png", "summary.json"):
        (tmp_path / name).write_text("x")
    assert _written(str(tmp_path)) == "log and plots"
    (tmp_path / "flight.mcap").write_text("x")
    assert _written(str(tmp_path)) == "log, plots and MCAP"
    (tmp_path / "video.mp4").write_text("x")
    assert _written(str(tmp_path)) == "log, plots, video and MCAP"
    assert _written(str(tmp_path / "missing")) == "summary"
    (tmp_path / "video.mp4").unlink()
    report = {"success": True, "scenario": "paper-1", "duration_s": 28.4, "phase": "LAND", "collisions": 0,
              "min_clearance_m": 0.108, "phase_durations_s": {"ALIGN": 7.5}, "out": str(tmp_path)}
    _print_summary(report, single=True)
    out = capsys.readouterr().out
    assert f"log, plots and MCAP: {tmp_path}" in out and "video" not in out
