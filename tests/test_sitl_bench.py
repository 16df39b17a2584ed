"""``python -m sitl.bench``: the SITL's own speed figures come out (a smoke run, no speed asserted)."""

from sitl import bench


def test_the_sitl_bench_runs_and_reports_each_part():
    out = bench.run(seconds=0.3, frames=3)
    assert out["physics_and_camera"]["frames_rendered"] >= 1 and out["physics_and_camera"]["sim_s"] >= 0.3
    assert out["render"]["width"] == 480 and out["render"]["clean_ms_mean"] > 0 and out["render"]["sensor_ms_mean"] > 0
