"""Property-based fuzzing (hypothesis) of the project's input paths: config and scenario loaders, the
vision entry points and the command line.

The property everywhere: bad input gives the project's typed error (a PassageError) or a safe answer
(None, a failed item), never another exception and never a hang.  Cases per test: the ``ci`` profile
(default) runs ``max_examples`` below; ``HYPOTHESIS_PROFILE=deep`` runs ten times as many.
"""

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.config import CameraModel, MissionConfig, Window, load_config
from companion.errors import PassageError
from companion.tomlio import dumps_toml, from_dict

settings.register_profile("ci", max_examples=150, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("deep", max_examples=1500, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# -- plain data as TOML gives it ----------------------------------------------------------------------
scalars = st.one_of(st.booleans(), st.integers(-2**70, 2**70), st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=12))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=5),
                                                       st.dictionaries(st.text(max_size=8), inner, max_size=5)),
                      max_leaves=20)


def keys_of(cls) -> list[str]:
    """Every leaf key of a config dataclass, dotted as its TOML tables nest."""
    import dataclasses

    def walk(c, prefix=""):
        for f in dataclasses.fields(c):
            t = f.default_factory() if f.default_factory is not dataclasses.MISSING else None  # type: ignore[misc]
            if t is not None and dataclasses.is_dataclass(t):
                yield from walk(type(t), f"{prefix}{f.name}.")
            else:
                yield f"{prefix}{f.name}"
    return list(walk(cls))


CONFIG_KEYS = keys_of(MissionConfig)


@st.composite
def config_like(draw, keys=CONFIG_KEYS):
    """Mostly real keys (nested as the tables are) with random values, some unknown keys."""
    data: dict = {}
    for key in draw(st.lists(st.sampled_from(keys), max_size=6)):
        *tables, leaf = key.split(".")
        d = data
        for t in tables:
            d = d.setdefault(t, {}) if isinstance(d.get(t, {}), dict) else {}
        d[leaf] = draw(values)
    if draw(st.booleans()):
        data[draw(st.text(min_size=1, max_size=6))] = draw(values)
    return data


def _typed_or_ok(fn, *args, **kwargs):
    try:
        return fn(*args, **kwargs)
    except PassageError:
        return None


@given(config_like())
def test_fuzz_config_from_data(data):
    cfg = _typed_or_ok(from_dict, MissionConfig, data)
    assert cfg is None or isinstance(cfg, MissionConfig)


@given(st.one_of(st.binary(max_size=400), config_like().map(lambda d: _dump_or_bytes(d))))
def test_fuzz_config_file(blob):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mission.toml"
        path.write_bytes(blob)
        cfg = _typed_or_ok(load_config, path)
        assert cfg is None or isinstance(cfg, MissionConfig)


def _dump_or_bytes(d) -> bytes:
    try:
        return dumps_toml(d).encode()
    except Exception:  # values TOML cannot hold (None, mixed arrays): random bytes of it instead
        return json.dumps(d, default=str).encode()


@given(st.data())
def test_fuzz_scenario_loader(data):
    from sitl.scenarios import Scenario, loads

    d = data.draw(config_like(keys_of(Scenario)))
    sc = _typed_or_ok(Scenario.from_dict, d)
    assert sc is None or isinstance(sc, Scenario)
    text = data.draw(st.one_of(st.text(max_size=300), st.just(_dump_or_bytes(d).decode(errors="replace"))))
    sc = _typed_or_ok(loads, text)
    assert sc is None or isinstance(sc, Scenario)


# -- vision -----------------------------------------------------------------------------------------
@st.composite
def arrays(draw):
    """Images of every kind a broken camera or caller could hand over, most of them plausible."""
    kind = draw(st.sampled_from(["bgr", "bgr", "bgr", "shape", "dtype", "object"]))
    if kind == "object":
        return draw(st.one_of(st.none(), st.integers(), st.text(max_size=3), st.lists(st.integers(), max_size=3)))
    if kind == "shape":
        shape = tuple(draw(st.lists(st.integers(0, 40), min_size=0, max_size=4)))
        return np.zeros(shape, np.uint8)
    h, w = (360, 480) if draw(st.booleans()) else (draw(st.integers(1, 400)), draw(st.integers(1, 500)))
    dtype = np.uint8 if kind == "bgr" else draw(st.sampled_from([np.float32, np.uint16, np.int8, np.bool_]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    style = draw(st.sampled_from(["noise", "flat", "blocks", "quad"]))
    if style == "noise":
        img = rng.integers(0, 256, (h, w, 3))
    elif style == "flat":
        img = np.full((h, w, 3), draw(st.integers(0, 255)))
    elif style == "blocks":
        small = rng.integers(0, 256, (max(1, h // 40), max(1, w // 40), 3))
        img = np.kron(small, np.ones((40, 40, 1)))[:h, :w]
        img = np.pad(img, ((0, h - img.shape[0]), (0, w - img.shape[1]), (0, 0)))
    else:  # a dark quad on a bright wall, anywhere, any size
        import cv2

        img = np.full((h, w, 3), 200, np.uint8)
        pts = rng.uniform(-0.3, 1.3, (4, 2)) * [w, h]
        cv2.fillPoly(img, [pts.astype(np.int32)], (20, 20, 20))
    return np.ascontiguousarray(img).astype(dtype)


def _check_obs(obs):
    if obs is None:
        return
    assert np.all(np.isfinite(np.asarray(obs.corners_px))) and np.asarray(obs.corners_px).shape == (4, 2)
    assert math.isfinite(obs.depth_m) and obs.depth_m > 0
    assert all(math.isfinite(v) for v in obs.center_px) and math.isfinite(obs.yaw_error_px)


@given(arrays(), st.sampled_from(["dark", "bright", "either"]))
def test_fuzz_window_detector(image, polarity):
    from companion.vision.detector import WindowDetector

    shape = getattr(image, "shape", ())
    cam = CameraModel()
    if len(shape) == 3 and shape[:2] != (360, 480) and min(shape[:2]) >= 8:
        cam = _typed_or_ok(cam.scaled, shape[1], shape[0]) or cam
    _check_obs(_typed_or_ok(WindowDetector(cam, Window(), polarity=polarity).detect, image))


_REFERENCE = None


def _reference():
    global _REFERENCE
    if _REFERENCE is None:
        from sitl import synthetic as S

        world = S.inside_world(3, Window())
        ref = world.render(S.REFERENCE_POSE, camera=CameraModel())
        _REFERENCE = (ref.image, np.asarray(ref.corners_px))
    return _REFERENCE


corner_sets = st.one_of(
    st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=2, max_size=2),
             min_size=0, max_size=5),
    st.lists(st.lists(st.floats(-100, 600), min_size=2, max_size=2), min_size=4, max_size=4),
    st.tuples(st.floats(0, 480), st.floats(0, 360)).map(lambda p: [list(p)] * 4),                # all equal
    st.tuples(st.floats(0, 400), st.floats(1, 20)).map(lambda p: [[p[0] + k * p[1], 100.0] for k in range(4)]),  # collinear
)


@given(corner_sets, st.booleans())
@settings(max_examples=settings.default.max_examples // 2)
def test_fuzz_homography_locator_constructor(corners, real_image):
    from companion.vision.homography import HomographyLocator

    image, _ = _reference()
    img = image if real_image else np.full_like(image, 128)
    loc = _typed_or_ok(HomographyLocator, img, corners, CameraModel(), Window())
    if loc is not None:  # accepted: then it must be a quad a locator can work with
        from companion.vision.checks import check_quad

        check_quad(loc.reference_corners, img.shape[1], img.shape[0])


_LOCATOR = None


@given(arrays())
@settings(max_examples=settings.default.max_examples * 2 // 3)
def test_fuzz_homography_locate(image):
    from companion.vision.homography import HomographyLocator

    global _LOCATOR
    if _LOCATOR is None:
        _LOCATOR = HomographyLocator(*_reference(), CameraModel(), Window())
    _check_obs(_typed_or_ok(_LOCATOR.locate, image))


# -- the command line ---------------------------------------------------------------------------------
FLAG_VALUES = st.one_of(st.integers(-2**64, 2**64).map(str), st.sampled_from(["", "-", "--", "nan", "1e309", "0"]),
                        st.text(max_size=8))


@given(st.lists(st.one_of(st.sampled_from(["sim", "detect", "bench", "fly", "--jobs", "--trials", "--seed",
                                           "--scenario", "--out", "--config", "--frames", "--repeats", "--json",
                                           "--live", "-v", "--vehicle", "--fx", "--width"]), FLAG_VALUES),
                max_size=8))
def test_fuzz_cli_arguments(argv):
    """Random command lines: argparse refuses (exit 2) or the pre-flight checks refuse with a PassageError,
    both before anything heavy; nothing else escapes."""
    from companion.cli import build_parser
    from companion.commands import sim

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        assert exc.code in (0, 2)
        return
    if args.command == "sim":
        try:
            sim.check_arguments(args)
            sim.flight_options(args)
        except PassageError:
            pass


@given(st.binary(max_size=600), st.sampled_from([".png", ".jpg", ".bmp", ".tif", ""]))
@settings(max_examples=settings.default.max_examples * 2 // 3)
def test_fuzz_detect_command_on_random_files(blob, suffix):
    import contextlib
    import io

    from companion.cli import main

    buf, err = io.StringIO(), io.StringIO()
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        bad = Path(tmp) / f"x{suffix}"
        bad.write_bytes(blob)
        rc = main(["detect", "--json", str(bad)])
    out = buf.getvalue().strip().splitlines()
    assert "Traceback" not in err.getvalue()
    assert rc in (0, 1) and len(out) == 1
    assert json.loads(out[0])["image"] == str(bad)
