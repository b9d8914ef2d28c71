"""The import rules of the project, checked on the source with ``ast`` (module- and function-level imports,
``TYPE_CHECKING`` blocks included):

- no import cycle among the modules of ``opnav/``;
- no upward import inside ``opnav/``: each module has a layer (:data:`LAYERS`, by longest prefix) and
  imports only modules of its own layer or below; ``opnav.sim`` and ``opnav.limb`` never import each other;
- ``opnav`` imports neither ``filter`` nor ``replay``; ``filter`` does not import ``replay``;
- ``rerun`` and ``argparse`` are imported only in ``replay/`` (of the installed packages; the benchmark
  scripts in ``scripts/`` are command-line programs of their own).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

LAYERS = {
    "opnav._lazy": 0, "opnav.failure": 0, "opnav.stats": 0, "opnav.robust": 0, "opnav.photometry": 0,
    "opnav.camera": 0, "opnav.bodies": 0, "opnav.geometry": 0, "opnav.frame": 0, "opnav.workers": 0,
    "opnav.image": 1,
    "opnav.sim": 2, "opnav.mcap_format": 2, "opnav.ingest": 3, "opnav.stars.detect": 2,
    "opnav.limb": 3, "opnav.stars.catalog": 3,
    "opnav.measure": 4,
    "opnav.stars": 5,
    "opnav": 6,
}  # fmt: skip
"""Layer of each module by its longest matching prefix; ``opnav`` itself (the package face) is on top."""

NEVER = {("opnav.sim", "opnav.limb"), ("opnav.limb", "opnav.sim")}
"""(importer prefix, imported prefix) pairs that are forbidden whatever the layers say."""


def module_files(root: Path, package: str) -> dict[str, Path]:
    """Dotted module name → file, for every ``.py`` under ``root/package``."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def imported_names(module: str, path: Path) -> set[str]:
    """Every dotted name ``module`` imports (``from a.b import c`` gives ``a.b`` and ``a.b.c``), relative ones resolved."""
    base = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:
                parts = base.split(".")[: len(base.split(".")) - node.level + 1]
                mod = ".".join(parts + ([mod] if mod else []))
            names.add(mod)
            names.update(f"{mod}.{a.name}" for a in node.names)
    return names


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Module → the package's modules it imports (a name resolves to its longest module prefix; imports of
    one's own ancestors, i.e. package faces, are not edges)."""
    mods = module_files(root, package)
    graph = {m: set() for m in mods}
    for m, path in mods.items():
        for name in imported_names(m, path):
            while name and name not in mods:
                name = name.rpartition(".")[0]
            if name and name != m and not m.startswith(name + "."):
                graph[m].add(name)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif w not in index:
                index[w] = low[w] = counter[0]
                counter[0] += 1
                stack.append(w)
                on.add(w)
                work.append((w, iter(sorted(graph[w]))))
            elif w in on:
                low[v] = min(low[v], index[w])
    return out


def _prefix(module: str, table) -> str | None:
    parts = module.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in table:
            return ".".join(parts[:k])
    return None


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    """Imports that go up a layer, or between a :data:`NEVER` pair."""
    bad = []
    for m, deps in graph.items():
        for d in deps:
            lm, ld = LAYERS[_prefix(m, LAYERS)], LAYERS[_prefix(d, LAYERS)]
            if ld > lm:
                bad.append(f"{m} (layer {lm}) imports {d} (layer {ld})")
            for a, b in NEVER:
                if (m == a or m.startswith(a + ".")) and (d == b or d.startswith(b + ".")):
                    bad.append(f"{m} imports {d}: {a} and {b} never import each other")
    return bad


def foreign_imports(root: Path, package: str, forbidden: tuple[str, ...]) -> list[str]:
    """``module imports name`` for every import of a ``forbidden`` top-level package inside ``package``."""
    out = []
    for m, path in module_files(root, package).items():
        for name in imported_names(m, path):
            if name.split(".")[0] in forbidden:
                out.append(f"{m} imports {name}")
    return sorted(set(out))


def test_opnav_has_no_import_cycle():
    assert cycles(import_graph(ROOT, "opnav")) == []


def test_every_opnav_module_has_a_layer_and_imports_only_down():
    graph = import_graph(ROOT, "opnav")
    assert [m for m in graph if _prefix(m, LAYERS) is None] == []
    assert layer_violations(graph) == []


def test_library_packages_do_not_import_upward_or_the_cli():
    assert foreign_imports(ROOT, "opnav", ("filter", "replay", "rerun", "argparse")) == []
    assert foreign_imports(ROOT, "filter", ("replay", "rerun", "argparse")) == []


@pytest.fixture
def planted(tmp_path):
    """A small package with a cycle (a ↔ b), an upward import (image → limb) and a sim → limb import."""
    pkg = tmp_path / "opnav"
    (pkg / "image").mkdir(parents=True)
    (pkg / "limb").mkdir()
    (pkg / "sim").mkdir()
    for d in (pkg, pkg / "image", pkg / "limb", pkg / "sim"):
        (d / "__init__.py").write_text("")
    (pkg / "camera.py").write_text("from opnav import geometry\n")
    (pkg / "geometry.py").write_text("def f():\n    import opnav.camera\n")
    (pkg / "image" / "gradient.py").write_text("from opnav.limb.fit import fit_limb\n")
    (pkg / "limb" / "fit.py").write_text("from ..image import gradient\n")
    (pkg / "sim" / "render.py").write_text("from opnav.limb import fit\nimport rerun\n")
    return tmp_path


def test_the_checks_catch_planted_violations(planted):
    graph = import_graph(planted, "opnav")
    assert sorted(map(tuple, cycles(graph))) == [("opnav.camera", "opnav.geometry"),
                                                 ("opnav.image.gradient", "opnav.limb.fit")]
    bad = layer_violations(graph)
    assert "opnav.image.gradient (layer 1) imports opnav.limb.fit (layer 3)" in bad
    assert "opnav.sim.render imports opnav.limb.fit: opnav.sim and opnav.limb never import each other" in bad
    assert foreign_imports(planted, "opnav", ("rerun",)) == ["opnav.sim.render imports rerun"]


def test_the_tests_import_the_real_packages():
    """``tests/opnav``, ``tests/filter`` and ``tests/replay`` mirror the packages; an import must still find the
    packages themselves, not the test folders."""
    import filter as filter_pkg

    import opnav
    import replay

    for pkg in (opnav, filter_pkg, replay):
        assert Path(pkg.__file__).resolve().parent == ROOT / pkg.__name__
