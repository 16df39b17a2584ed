"""Speed of the SITL world on this machine: ``python -m sitl.bench [--seconds S] [--scenario NAME]``.

Prints one JSON object:

* ``physics_rate_hz``: the physics rate (1 / timestep) and ``control_rate_hz`` the flight controller's;
* ``physics_only``: a scripted flight (take-off, velocity legs, a move, a turn) without rendering:
  ``realtime_factor`` (sim seconds per wall second), ``physics_steps_per_s``, ``us_per_physics_step``;
* ``render``: per 480 x 360 frame, ``clean_ms`` (MuJoCo render + read-back) and ``sensor_ms`` (noise, gain,
  blur), mean and 95th percentile, with the GL backend and ``LP_NUM_THREADS`` (llvmpipe's thread count;
  ``--llvmpipe-threads 1`` measures one core, it must be set before the first GL context);
* ``physics_and_camera``: the same flight with the camera streaming at its frame rate (30 fps):
  ``realtime_factor``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def _flight(world, seconds: float) -> None:
    world.takeoff()
    world.run_until(lambda: world.autopilot.done, 10.0)
    legs = [(0.3, 0.0, 0.0, 0.0), (0.0, 0.2, -0.1, 0.2), (-0.2, -0.2, 0.1, -0.2), (0.1, 0.0, 0.0, 0.3)]
    k = 0
    t_end = world.time_s + seconds
    while world.time_s < t_end - 1e-6:
        f, r, d, y = legs[k % len(legs)]
        world.command_velocity(f, r, d, y, timeout_s=1e9)
        world.run_until_time(min(t_end, world.time_s + 2.0))
        k += 1


def run(seconds: float = 20.0, scenario_name: str = "paper-1", frames: int = 150) -> dict:
    import numpy as np

    from sitl.render import gl_backend
    from sitl.scenarios import builtin
    from sitl.world import World

    sc = builtin(scenario_name)[0]
    out: dict = {"scenario": sc.name, "physics_rate_hz": round(1.0 / sc.physics.timestep_s, 3),
                 "control_rate_hz": round(1.0 / sc.physics.control_dt_s, 3)}
    # physics only (after a short untimed warm-up flight)
    _flight(World(sc, render=False), 2.0)
    w = World(sc, render=False)
    t0 = time.perf_counter()
    _flight(w, seconds)
    wall = time.perf_counter() - t0
    steps = w.time_s / w.dt
    out["physics_only"] = {"sim_s": round(w.time_s, 3), "wall_s": round(wall, 3),
                           "realtime_factor": round(w.time_s / wall, 1),
                           "physics_steps_per_s": round(steps / wall),
                           "us_per_physics_step": round(wall / steps * 1e6, 2)}
    w.close()
    # rendering
    w = World(sc)
    w.set_pose((0.0, 0.0, -0.4), 0.0)
    w.camera.sensor.apply(w.render_pinhole(), 0.0)  # GL context, textures and the noise bank: once, untimed
    clean, sensor = [], []
    for k in range(frames):
        w.set_pose((0.5 + 0.01 * k, 0.002 * k, -0.6 - 0.002 * k), 0.002 * k)
        t1 = time.perf_counter()
        rgb = w.render_pinhole()
        t2 = time.perf_counter()
        w.camera.sensor.apply(rgb, k / 30.0, (20.0, 5.0))
        t3 = time.perf_counter()
        clean.append(t2 - t1)
        sensor.append(t3 - t2)
    cam = sc.camera.model
    out["render"] = {"width": cam.width, "height": cam.height, "backend": gl_backend(),
                     "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS", "default"),
                     "clean_ms_mean": round(1e3 * float(np.mean(clean)), 3),
                     "clean_ms_p95": round(1e3 * float(np.percentile(clean, 95)), 3),
                     "sensor_ms_mean": round(1e3 * float(np.mean(sensor)), 3),
                     "sensor_ms_p95": round(1e3 * float(np.percentile(sensor, 95)), 3)}
    w.close()
    # physics + camera streaming at the frame rate
    w = World(sc)
    w.render_frame()  # create the GL context, upload the textures, draw the noise bank: once, untimed
    w.streaming = True
    t0 = time.perf_counter()
    _flight(w, seconds)
    wall = time.perf_counter() - t0
    out["physics_and_camera"] = {"sim_s": round(w.time_s, 3), "wall_s": round(wall, 3), "fps": sc.camera.fps,
                                 "frames_rendered": w.frames_rendered,
                                 "realtime_factor": round(w.time_s / wall, 1)}
    w.close()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="sim seconds per flight (default 20)")
    ap.add_argument("--scenario", default="paper-1")
    ap.add_argument("--frames", type=int, default=150, help="frames for the render timing")
    ap.add_argument("--llvmpipe-threads", type=int, default=None,
                    help="set LP_NUM_THREADS for Mesa's llvmpipe (1 = one core)")
    args = ap.parse_args(argv)
    if args.llvmpipe_threads is not None:
        if "sitl.world" in sys.modules:
            print("warning: LP_NUM_THREADS set after the GL driver may have loaded", file=sys.stderr)
        os.environ["LP_NUM_THREADS"] = str(args.llvmpipe_threads)
    print(json.dumps(run(args.seconds, args.scenario, args.frames), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
