"""ARCHITECTURE.md stays true: lower layers never import upper ones, every package is placed in a layer, and the
README's Python example runs."""
import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "tsaero"


def layer_table():
    text = (ROOT / "ARCHITECTURE.md").read_text()
    layers = {}
    for m in re.finditer(r"^\| (\d) \| ([a-z_, ]+) \|", text, re.M):
        for name in m.group(2).split(","):
            layers[name.strip()] = int(m.group(1))
    return layers


def _unit(module: str) -> str:
    """The layer unit of a module: its first component under tsaero (a subpackage or a top-level module)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def imports(path: Path, root: Path = SRC):
    """(line, absolute tsaero module) of every import in a source file, including those inside functions."""
    mod = ".".join(("tsaero",) + path.relative_to(root).with_suffix("").parts)
    package = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [target] if node.module else [f"{target}.{a.name}" for a in node.names]
            for t in names:
                if t.startswith("tsaero"):
                    yield node.lineno, t
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("tsaero"):
                    yield node.lineno, a.name


def test_every_package_is_in_a_layer():
    layers = layer_table()
    units = {p.stem if p.is_file() else p.name for p in SRC.iterdir()
             if (p.suffix == ".py" and p.stem != "__init__") or (p.is_dir() and (p / "__init__.py").exists())}
    assert units <= set(layers), units - set(layers)


def test_lower_layers_never_import_upper_ones():
    layers = layer_table()
    bad = []
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC)
        if rel.parts == ("__init__.py",):
            continue  # the package entry re-exports the public API (lazily)
        own = layers[rel.parts[0].removesuffix(".py")]
        for line, target in imports(path):
            unit = _unit(target)
            if unit and layers.get(unit, -1) > own:
                bad.append(f"{rel}:{line} imports {target} (layer {layers[unit]} > {own})")
    assert not bad, "\n".join(bad)


def test_the_layering_check_sees_a_violation(tmp_path):
    """The check itself: relative and absolute upward imports in a lower layer are resolved and found."""
    fake = tmp_path / "tsaero" / "mesh" / "probe.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("from ..analyses import flutter\n\ndef f():\n    import tsaero.cli\n    from . import ogrid\n")
    found = [t for _, t in imports(fake, tmp_path / "tsaero")]
    assert found == ["tsaero.analyses", "tsaero.cli", "tsaero.mesh.ogrid"], found
    assert layer_table()["analyses"] > layer_table()["mesh"] and layer_table()["cli"] > layer_table()["mesh"]


def test_readme_python_example_runs(tmp_path, monkeypatch):
    """The README's "Using tsaero from Python" block, run as written (on the tiny mesh it names)."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Using tsaero from Python.*?```python\n(.*?)```", text, re.S)
    assert block, "README has no Python example"
    monkeypatch.chdir(tmp_path)
    exec(compile(block.group(1), "README.md", "exec"), {})
    assert (tmp_path / "results" / "readme-flutter" / "summary.json").exists()


def test_package_entry_sets_the_xla_scheduler_flag_unless_the_user_did():
    """`import tsaero` turns XLA's concurrency-optimized CPU scheduler off (it ran the residuals' jvps at half
    speed) by XLA_FLAGS, keeping the user's other flags, and leaves a user's own choice of it alone."""
    import os
    import subprocess
    import sys

    def flags(env_flags):
        env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
        if env_flags is not None:
            env["XLA_FLAGS"] = env_flags
        code = "import os, tsaero, jax; jax.numpy.zeros(1).block_until_ready(); print(os.environ['XLA_FLAGS'])"
        return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                              check=True).stdout.strip()

    off = "--xla_cpu_enable_concurrency_optimized_scheduler=false"
    assert flags(None) == off
    assert flags("--xla_cpu_enable_fast_math=false") == f"--xla_cpu_enable_fast_math=false {off}"
    own = "--xla_cpu_enable_concurrency_optimized_scheduler=true"
    assert flags(own) == own
