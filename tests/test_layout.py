"""The import rules: companion uses vehicles; sitl never imports the controller or mission.

Only the leaf modules companion.config, companion.errors, companion.geometry, companion.tomlio and
companion.validators are shared vocabulary that vehicles and sitl may import; of companion, only the
command line (companion/commands) reaches into sitl (scenario names, test scenes for the benchmark).  Checked on the source (ast), so it holds for every module, imported
or not.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED_LEAVES = {"companion.config", "companion.errors", "companion.geometry", "companion.tomlio",
                 "companion.validators"}


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def test_sitl_never_imports_controller_mission_or_vehicles():
    for path in modules("sitl"):
        for name in imports_of(path):
            if name.startswith("companion"):
                assert name in SHARED_LEAVES, f"{path.relative_to(ROOT)} imports {name}"
            assert not name.startswith("vehicles"), f"{path.relative_to(ROOT)} imports {name}"


def test_vehicles_use_only_the_shared_leaves_and_only_sim_uses_sitl():
    for path in modules("vehicles"):
        for name in imports_of(path):
            if name.startswith("companion"):
                assert name in SHARED_LEAVES, f"{path.relative_to(ROOT)} imports {name}"
            if name.startswith("sitl"):
                assert path.name == "sim.py" or "sim" in path.parts, f"{path.relative_to(ROOT)} imports {name}"


def test_companion_library_never_imports_sitl():
    for path in modules("companion"):
        if "commands" in path.parts:
            continue
        for name in imports_of(path):
            assert not name.startswith("sitl"), f"{path.relative_to(ROOT)} imports {name}"


def test_shared_leaves_import_nothing_else_from_the_project():
    for leaf in SHARED_LEAVES:
        path = ROOT / (leaf.replace(".", "/") + ".py")
        for name in imports_of(path):
            assert not name.startswith(("vehicles", "sitl")), f"{leaf} imports {name}"
            if name.startswith("companion"):
                assert name in SHARED_LEAVES, f"{leaf} imports {name}"


def test_library_code_does_not_print():
    for package in ("companion", "vehicles", "sitl"):
        for path in modules(package):
            if "commands" in path.parts or path.name in ("cli.py", "__main__.py") or path.name == "bench.py":
                continue
            tree = ast.parse(path.read_text())
            calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "print"]
            assert not calls, f"{path.relative_to(ROOT)} prints; use logging"


def test_flight_log_outputs_stay_out_of_sitl_and_vehicles():
    """The MCAP/live sink and the replay are companion-side: vehicles and sitl never import them."""
    for package in ("sitl", "vehicles"):
        for path in modules(package):
            for name in imports_of(path):
                assert name not in ("companion.foxglove_sink", "companion.replay", "foxglove", "mcap"), \
                    f"{path.relative_to(ROOT)} imports {name}"


def test_mavlink_backend_and_cameras_keep_sitl_out():
    """The MAVLink backend never imports sitl; of the camera sources only ``sim`` does (the real ones stay
    free of MuJoCo); the scripted autopilot never imports vehicles or the mission."""
    for path in modules("vehicles/mavlink") + modules("vehicles/cameras"):
        for name in imports_of(path):
            if name.startswith("sitl"):
                assert path.relative_to(ROOT).as_posix() == "vehicles/cameras/sim.py", \
                    f"{path.relative_to(ROOT)} imports {name}"
    for path in modules("sitl/mavlink"):
        for name in imports_of(path):
            assert not name.startswith(("vehicles", "companion.mission", "companion.control")), \
                f"{path.relative_to(ROOT)} imports {name}"


def test_vehicle_urls_import_backends_lazily():
    """vehicles.urls names backends as strings; importing it imports no backend (MuJoCo, PyAV, MAVSDK)."""
    tree = ast.parse((ROOT / "vehicles" / "urls.py").read_text())
    top = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            top.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            top.add(node.module)
    assert not {n for n in top if n.startswith(("vehicles.sim", "vehicles.tello", "vehicles.mavlink", "sitl"))}


#: The rooms of sitl, lowest first: a room imports only rooms below it (emulators and tools, not listed,
#: may use any of them).
SITL_ROOMS = ["scenarios", "textures", "render", "aero", "dynamics", "layout", "truth", "model", "camera",
              "world", "runner"]


def test_sitl_rooms_import_downwards_only():
    rank = {name: i for i, name in enumerate(SITL_ROOMS)}
    for path in modules("sitl"):
        rel = path.relative_to(ROOT / "sitl").with_suffix("")
        room = rel.parts[0]
        if room not in rank:
            continue
        for name in imports_of(path):
            parts = name.split(".")
            if parts[0] != "sitl" or len(parts) < 2 or parts[1] == room:
                continue
            assert parts[1] in rank and rank[parts[1]] < rank[room], \
                f"sitl/{'/'.join(rel.parts)} imports {name}: sitl's rooms import downwards only ({SITL_ROOMS})"


def test_only_the_world_and_its_runner_step_the_world():
    """Vehicles and emulators drive the world through sitl.runner.WorldRunner, never World.step itself."""
    stepping = {"step", "run_for", "run_until", "run_until_time"}
    for package in ("vehicles", "sitl"):
        for path in modules(package):
            if path.name in ("world.py", "runner.py", "bench.py"):
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                        and node.func.attr in stepping:
                    target = ast.unparse(node.func.value)
                    assert "world" not in target.lower(), f"{path.relative_to(ROOT)} calls {target}.{node.func.attr}"


#: Modules over the limit, with the issue that is splitting them (the limit is a team standard).
OVER_LIMIT_KNOWN: dict[str, str] = {}  # path -> why it may be over the limit for now (none today)


def test_no_module_over_600_lines():
    for package in ("companion", "vehicles", "sitl"):
        for path in modules(package):
            rel = str(path.relative_to(ROOT))
            n = len(path.read_text().splitlines())
            if rel in OVER_LIMIT_KNOWN:
                continue
            assert n <= 600, f"{rel} has {n} lines: split it into modules named for what they hold"
