"""The house's shape (docs/architecture.md): the stages import downstream to upstream only
(the import-linter contracts in pyproject.toml), no module is in an import cycle, every
module belongs to a layer, and the contract catches an import against the flow."""

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or "lint-imports"


def lint(src: Path, config: Path = ROOT / "pyproject.toml"):
    """``lint-imports`` on the package under ``src`` with the repository's contracts."""
    return subprocess.run([LINT, "--config", str(config), "--no-cache"], cwd=ROOT,
                          env={"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"},
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def graph():
    sys.path.insert(0, str(ROOT / "src"))
    try:
        return grimp.build_graph("viscal", cache_dir=None, exclude_type_checking_imports=True)
    finally:
        sys.path.remove(str(ROOT / "src"))


def _layers() -> list[str]:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    (stages,) = [c for c in cfg["contracts"] if c["type"] == "layers"]
    out = []
    for layer in stages["layers"]:
        for part in layer.replace("|", ":").split(":"):
            out.append("viscal." + part.strip().strip("()"))
    return out


def test_contracts_are_kept():
    r = lint(ROOT / "src")
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "0 broken" in r.stdout


def test_no_module_is_in_an_import_cycle(graph):
    """Tarjan's strongly connected components of the module graph (imports inside functions
    count: grimp reads them) are all single modules."""
    index, low, stack, on, cycles = {}, {}, [], set(), []
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for m in sorted(graph.modules):
        if m not in index:
            visit(m)
    assert cycles == []


def test_every_module_is_in_a_layer(graph):
    """A new module must be placed in the stage order (a stage's cli.py is wiring; a
    package's ``__init__`` holds no code of a stage)."""
    layers = _layers()
    stray = []
    for m in sorted(graph.modules):
        last = m.rsplit(".", 1)[-1]
        if last.endswith("cli") or any(m == p or m.startswith(p + ".") for p in layers):
            continue
        if (ROOT / "src" / Path(*m.split("."))).is_dir():  # a package: its __init__
            continue
        stray.append(m)
    assert stray == []


def test_an_import_against_the_flow_breaks_the_contract(tmp_path):
    """The contract can fail: the model reader importing the engine that fits it (as it
    once did) is reported as broken, naming both modules."""
    shutil.copytree(ROOT / "src" / "viscal", tmp_path / "viscal",
                    ignore=shutil.ignore_patterns("__pycache__", "*.png", "*.html", "data"))
    f = tmp_path / "viscal" / "robots" / "modelfile.py"
    f.write_text(f.read_text() + "\n\ndef _late():\n    from viscal.calibrate.priors import "
                                 "default_sigmas\n    return default_sigmas\n")
    r = lint(tmp_path)
    assert r.returncode == 1, r.stdout[-2000:] + r.stderr[-2000:]
    assert "BROKEN" in r.stdout and "viscal.robots.modelfile -> viscal.calibrate.priors" in r.stdout
