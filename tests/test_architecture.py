"""The shape of the code: no import circles, no stage reaching back up, small modules."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dexgen", "gqcnn")
MAX_LINES = 400


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (at the top or inside functions)."""
    mods = _modules()
    graph = {}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        package = name if is_pkg else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            deps |= {t for t in targets if t in mods and t != name}
        graph[name] = {d for d in deps if not (name.startswith(d + ".") and d in PACKAGES)}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (found := visit(m)):
                return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_no_import_circles():
    cycle = _cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_no_stage_reaches_back_up():
    graph = import_graph()
    for name, deps in graph.items():
        if name.startswith("dexgen"):  # the generator never depends on the network package
            assert not any(d.startswith("gqcnn") for d in deps), (name, deps)
        commands = {d for d in deps if _is_command(d)}
        if not _is_command(name):
            assert not commands, f"{name} imports the command modules {commands}"
    # The image sampler's lower modules know nothing of the sampler or the policy above them.
    sampler = "dexgen.image_sampler"
    for low in ("depth_image", "edges", "clearance", "candidates"):
        assert not graph[f"{sampler}.{low}"] & {f"{sampler}.sampling", "gqcnn.policy"}, low


#: dexgen's stages, lowest first: a module imports only from its own stage or those before it.
LAYERS = ("common", "hardware", "mechanics", "physics", "meshes", "scene", "grasps",
          "image_sampler", "dataset", "audit", "cli")


def _is_command(name: str) -> bool:
    """A command module: dexgen.cli's (but its shared parser pieces, dexgen.cli.command), a
    package's ``cli`` or a ``*_cmd`` module."""
    if name in ("dexgen.cli", "dexgen.cli.command"):
        return False
    return name.startswith("dexgen.cli.") or name.endswith(".cli") or name.endswith("_cmd")


def _stage(name: str) -> int | None:
    parts = name.split(".")
    if parts[0] != "dexgen" or len(parts) < 2:
        return None
    return LAYERS.index(parts[1])


def test_dexgen_is_in_stages():
    top = sorted(p.name for p in (ROOT / "dexgen").iterdir()
                 if p.suffix == ".py" or (p.is_dir() and (p / "__init__.py").exists()))
    assert top == sorted(["__init__.py", *LAYERS]), top


def test_stages_import_only_downwards():
    graph = import_graph()
    for name, deps in graph.items():
        here = _stage(name)
        if here is None:
            continue
        up = {d for d in deps if (s := _stage(d)) is not None and s > here}
        assert not up, f"{name} ({LAYERS[here]}) imports from a later stage: {sorted(up)}"


def test_the_layer_check_sees_a_reach_up():
    assert _stage("dexgen.physics.trials") < _stage("dexgen.meshes.intake")
    assert _stage("dexgen") is None and _is_command("dexgen.cli.main")
    assert not _is_command("dexgen.cli.command") and _is_command("gqcnn.plan_cmd")


def test_modules_are_small():
    folders = (*PACKAGES, "tests", "benchmarks", "studies")
    files = [p for pkg in folders for p in (ROOT / pkg).rglob("*.py")]
    long = {str(p.relative_to(ROOT)): n for p in files
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_the_circle_finder_finds_circles():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None
