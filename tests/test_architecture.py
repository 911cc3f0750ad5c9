"""The shape of the code: imports flow one way, level by level, and the compiled loops read no schema
from another module's globals.

Levels (a module may import lower levels and, without a cycle, its own level; the algorithms are
independent of each other): base <- io <- ins and the camera / mount models <- filter, sim, georef
algorithms, evaluation <- pipelines (project files, process, georef run, reports) <- cli and demos.
So the simulator uses the camera and mount models but never a project-file reader or the filter.
Function-level imports count too: a cycle hidden in a function is still a cycle.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "vanpos"
LEVELS = [
    ("base", ["vanpos", "vanpos.units", "vanpos.earth", "vanpos.geodesy", "vanpos.rotation", "vanpos.timescale",
              "vanpos.errors", "vanpos.containers", "vanpos.grades", "vanpos.numba_cache",
              "vanpos.order_statistics"]),
    ("io", ["vanpos.io"]),
    ("models", ["vanpos.ins", "vanpos.georef.camera", "vanpos.georef.angles", "vanpos.georef.crs",
                "vanpos.georef.exterior"]),
    ("algorithms", ["vanpos.filter", "vanpos.sim", "vanpos.georef.calibrate", "vanpos.georef.intersect",
                    "vanpos.georef.products", "vanpos.georef.export", "vanpos.evaluation", "vanpos.catalogue"]),
    ("pipelines", ["vanpos.aot", "vanpos.project", "vanpos.runlog", "vanpos.process", "vanpos.init", "vanpos.simulated", "vanpos.georef.project",
                   "vanpos.georef.run", "vanpos.georef", "vanpos.report", "vanpos.project_keys"]),
    ("front", ["vanpos.cli", "vanpos.demo", "vanpos.georef.demo", "vanpos.docgen", "vanpos.batch", "vanpos.montecarlo"]),
]


def _modules():
    out = {}
    for path in SRC.rglob("*.py"):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _place(name):
    """(level index, group prefix) of a module: the longest prefix named in LEVELS."""
    best = None
    for index, (_, prefixes) in enumerate(LEVELS):
        for prefix in prefixes:
            if (name == prefix or name.startswith(prefix + ".")) and (best is None or len(prefix) > len(best[1])):
                best = (index, prefix)
    return best


def _imports(modules):
    edges = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                if base.startswith("vanpos"):
                    for alias in node.names:
                        full = f"{base}.{alias.name}"
                        found.add(full if full in modules else base)
            elif isinstance(node, ast.Import):
                found.update(a.name for a in node.names if a.name.startswith("vanpos"))
        edges[name] = found
    return edges


def test_every_module_has_a_level():
    unplaced = [name for name in _modules() if _place(name) is None]
    assert not unplaced, f"give these modules a level in LEVELS: {unplaced}"


def test_imports_flow_one_way():
    modules = _modules()
    wrong = []
    for importer, imported in _imports(modules).items():
        level, group = _place(importer)
        for target in imported:
            t_level, t_group = _place(target)
            if t_group == group:
                continue
            independent = LEVELS[level][0] == "algorithms"
            if t_level > level or (t_level == level and independent):
                wrong.append(f"{importer} ({LEVELS[level][0]}) imports {target} ({LEVELS[t_level][0]})")
    assert not wrong, "\n".join(sorted(wrong))


def test_no_import_cycle_between_groups():
    modules = _modules()
    graph = {}
    for importer, imported in _imports(modules).items():
        a = _place(importer)[1]
        graph.setdefault(a, set()).update(_place(t)[1] for t in imported if _place(t)[1] != a)
    seen, stack = set(), []

    def visit(node, path):
        if node in path:
            pytest.fail("import cycle: " + " -> ".join(path[path.index(node):] + [node]))
        if node in seen:
            return
        seen.add(node)
        for nxt in sorted(graph.get(node, ())):
            visit(nxt, path + [node])

    for node in sorted(graph):
        visit(node, stack)


def test_compiled_code_reads_no_schema_global():
    """Inside the compiled functions of the kernel, no value of the block or kind registries is read,
    neither a name imported from them nor a module-level name computed from one: numba would freeze it
    into its cache. Offsets and tables come in as arguments."""
    path = SRC / "filter" / "kernel.py"
    tree = ast.parse(path.read_text())
    derived = set()
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.module in ("vanpos.filter.layout", "vanpos.filter.measurements"):
            derived.update(a.asname or a.name for a in node.names)
    for node in tree.body:  # module-level names assigned from them, however indirectly
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and node.value is not None:
            if {n.id for n in ast.walk(node.value) if isinstance(n, ast.Name)} & derived:
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                derived.update(n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name))
    assert {"BLOCKS", "MISALIGNMENT_PAIRS"} <= derived
    compiled = [f for f in tree.body if isinstance(f, ast.FunctionDef)
                and any("njit" in ast.unparse(d) for d in f.decorator_list)]
    assert len(compiled) > 5
    for func in compiled:
        used = {n.id for n in ast.walk(func) if isinstance(n, ast.Name)}
        assert not used & derived, (func.name, used & derived)


def test_the_numba_cache_folder_changes_with_any_compiled_source(tmp_path):
    from vanpos import numba_cache

    for name in numba_cache.COMPILED_SOURCES:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text((SRC / name).read_text())
    key = numba_cache.cache_key(tmp_path)
    assert key == numba_cache.cache_key(SRC)
    for name in numba_cache.COMPILED_SOURCES:
        original = (tmp_path / name).read_text()
        (tmp_path / name).write_text(original + "\n# edited\n")
        assert numba_cache.cache_key(tmp_path) != key, name
        (tmp_path / name).write_text(original)
    # every module with compiled code, and every module those import names from, is in the key
    for path in SRC.rglob("*.py"):
        if "@njit" in path.read_text():
            assert str(path.relative_to(SRC)) in numba_cache.COMPILED_SOURCES, path


def test_the_numba_cache_folder_falls_back_where_home_cannot_be_written(tmp_path, monkeypatch):
    """A read-only cache folder (as for a user whose home or site-packages is read-only) sends the
    compiled code to a temporary folder of the same key, not into an error."""
    from numba.core import config

    from vanpos import numba_cache

    home = tmp_path / "home-cache"
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(config, "CACHE_DIR", config.CACHE_DIR)  # restored afterwards
    monkeypatch.setenv("XDG_CACHE_HOME", str(home))
    monkeypatch.setattr(numba_cache.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    # not writable below home (os.access: root could write anywhere, so the check is what is tested)
    monkeypatch.setattr(numba_cache.os, "access", lambda path, mode: not str(path).startswith(str(home)))
    folder = numba_cache.configure()
    assert folder.startswith(str(tmp_path / "tmp")) and folder.endswith(numba_cache.cache_key())
    monkeypatch.setattr(numba_cache.os, "access", lambda path, mode: False)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert numba_cache.configure() is None  # nowhere to write: numba is left to find a folder itself


def test_compiled_linear_algebra_runs_without_scipy_linalgs_package_init():
    """numba's start and compiled ``@`` / ``np.linalg.solve`` (the smoother's gains) find the two extension
    modules :func:`vanpos.numba_cache.load_blas` loads, so ``scipy.linalg``'s ``__init__`` (0.1 s of every
    run's start) never runs; the gains are numpy's; a later ``import scipy.linalg`` works as usual. In a fresh
    interpreter (this one has scipy.linalg already), and the compiled modules take numba only by that door."""
    code = """if True:
        import sys
        import numpy as np
        from vanpos.filter.smoother import _gains
        from vanpos.filter.kalman import pack_symmetric
        rng = np.random.default_rng(4)
        n, m = 5, 3
        A = rng.normal(size=(2, n, n))
        P = [a @ a.T + n * np.eye(n) for a in A]
        packed = np.empty((2, n * (n + 1) // 2))
        for k in range(2):
            pack_symmetric(P[k], packed[k])
        Phi = np.eye(n) + 0.1 * rng.normal(size=(n, n))
        Phi[m:] = 0.0
        Phi[m:, m:] = np.diag(rng.uniform(0.5, 1.0, n - m))
        gains = np.empty((1, n, n))
        _gains(packed, packed, Phi[None, :m].repeat(2, 0), np.diag(Phi)[None].repeat(2, 0), gains)
        P_pred = P[1]
        expected = np.linalg.solve(P_pred, Phi @ P[0]).T
        assert np.allclose(gains[0], expected, rtol=1e-12, atol=1e-14), (gains[0], expected)
        assert "scipy.linalg" not in sys.modules, "scipy.linalg's __init__ ran"
        assert "scipy.linalg.cython_lapack" in sys.modules
        import scipy.linalg
        from scipy.linalg import cython_blas
        assert np.allclose(scipy.linalg.solve(P_pred, Phi @ P[0]), expected.T)
        print("ok")
    """
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]
    for path in SRC.rglob("*.py"):
        if path.name != "numba_cache.py":
            assert "from numba import" not in path.read_text(), path


def test_every_public_function_and_class_has_a_docstring():
    missing = []
    for name, path in _modules().items():
        def visit(body, prefix):
            for node in body:
                if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
                    if ast.get_docstring(node) is None:
                        missing.append(f"{name}.{prefix}{node.name}")
                    if isinstance(node, ast.ClassDef):
                        visit(node.body, f"{prefix}{node.name}.")

        visit(ast.parse(path.read_text()).body, "")
    assert not missing, f"public without a docstring: {missing}"


def test_old_numba_cache_folders_are_removed_and_the_used_one_kept(tmp_path):
    """Each upgrade makes a new keyed cache folder: a run marks its own as used and removes the siblings
    unused for KEEP_DAYS, keeping recent ones (another vanpos beside this one) and anything not a cache."""
    import os
    import time

    from vanpos import numba_cache

    now = time.time()
    used, recent, stale, other = (tmp_path / n for n in ("numba-aaa", "numba-bbb", "numba-ccc", "notes"))
    for folder, age_days in ((used, 90), (recent, 5), (stale, numba_cache.KEEP_DAYS + 1), (other, 90)):
        folder.mkdir()
        (folder / "kernel.nbi").write_text("x")
        os.utime(folder, (now - age_days * 86400, now - age_days * 86400))
    numba_cache.prune(used, now=now)
    assert used.is_dir() and recent.is_dir() and other.is_dir() and not stale.exists()
    assert abs(used.stat().st_mtime - now) < 1.0  # marked as used: kept by the next run of another key
    numba_cache.prune(tmp_path / "absent" / "numba-x", now=now)  # nothing there: no error


def test_loading_blas_runs_no_scipy_init_and_leaves_scipy_whole_for_a_later_import():
    """:func:`vanpos.numba_cache.load_blas` loads the two extension modules (and ``scipy._cyutility``, which they
    import through the package) with the package standing in as its bare module, then removes it: ``scipy``'s
    ``__init__`` (18-33 ms) has not run, and a later ``import scipy`` runs it and gives the whole package, whose
    ``scipy.linalg.cython_blas`` is there as after an import through it. Where scipy is imported already, it is
    kept as it is."""
    code = """if True:
        import sys
        first = sys.argv[1] == "scipy-first"
        if first:
            import scipy
        import numpy as np
        from vanpos import numba_cache
        assert numba_cache.load_blas()
        assert {"scipy.linalg.cython_blas", "scipy.linalg.cython_lapack"} <= set(sys.modules)
        assert ("scipy" in sys.modules) == first and ("scipy._lib" in sys.modules) == first
        import scipy
        import scipy.linalg
        assert scipy.__version__ and scipy.LowLevelCallable and "scipy._lib" in sys.modules
        assert np.allclose(scipy.linalg.solve(np.eye(2) * 2.0, np.ones(2)), 0.5)
        from scipy.linalg import cython_lapack
        assert cython_lapack is sys.modules["scipy.linalg.cython_lapack"] and cython_lapack.__pyx_capi__
        # the package's attributes, as an import through it makes them
        assert scipy.linalg.cython_blas is sys.modules["scipy.linalg.cython_blas"]
        assert scipy.linalg.cython_lapack.__pyx_capi__
        assert not [f for f in sys.meta_path if type(f).__name__ == "_AttachToPackage"]
        print("ok")
    """
    for how in ("scipy-first", "vanpos-first"):
        out = subprocess.run([sys.executable, "-c", code, how], capture_output=True, text=True)
        assert out.returncode == 0 and out.stdout.strip() == "ok", (how, out.stderr[-3000:])


def test_the_package_gives_every_name_it_lists():
    """``from vanpos import *`` gives the containers and the error its ``__all__`` names (three of them were
    missing since the numba cache's set-up moved the containers' import)."""
    code = """if True:
        import vanpos
        from vanpos import *  # noqa: F401,F403
        missing = [name for name in vanpos.__all__ if not hasattr(vanpos, name)]
        assert not missing, missing
        print("ok")
    """
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
