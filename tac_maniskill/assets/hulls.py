"""On-disk cache of convex decompositions (coacd) and visual meshes for ``MeshShape``s.

Layout: ``<cache>/<key>-<mesh hash>/`` holds ``visual.obj``, ``hull_000.obj`` … and a
``manifest.json`` written last, listing every file with its SHA-256. An entry whose manifest is
missing, unreadable or disagrees with the files (a partial write, a corrupt file) is deleted and
rebuilt. The cache root is ``$TAC_MANISKILL_CACHE`` or ``~/.cache/tac_maniskill``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import trimesh

MANIFEST = "manifest.json"
COACD_THRESHOLD = 0.05  #: coacd concavity threshold; lower = more, tighter hulls


class CacheNotWritable(OSError):
    """The hull cache folder cannot be created or written; the message names it and the variable."""


def cache_root() -> Path:
    return Path(os.environ.get("TAC_MANISKILL_CACHE", Path.home() / ".cache" / "tac_maniskill"))


def mesh_hash(mesh: trimesh.Trimesh) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).round(7).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(str(COACD_THRESHOLD).encode())
    return h.hexdigest()[:16]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _valid_entry(entry: Path) -> list[Path] | None:
    """Hull paths of a complete entry, or None when the entry is missing, partial or corrupt."""
    try:
        manifest = json.loads((entry / MANIFEST).read_text())
        files = manifest["files"]
        hulls = manifest["hulls"]
        if not hulls:
            return None
        for name, digest in files.items():
            if _sha256(entry / name) != digest:
                return None
        if "visual.obj" not in files or any(h not in files for h in hulls):
            return None
        return [entry / h for h in hulls]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def decompose(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """Convex decomposition with coacd (in-process); a convex mesh is its own single hull and
    skips coacd. Raises if the mesh is not watertight."""
    if not mesh.is_watertight:
        raise ValueError("coacd input mesh must be watertight (build meshes as closed single bodies)")
    if mesh.is_convex:
        return [mesh.convex_hull]
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), threshold=COACD_THRESHOLD, seed=0)
    hulls = [trimesh.Trimesh(v, f).convex_hull for v, f in parts]
    if not hulls:
        raise RuntimeError("coacd returned no convex parts")
    return hulls


def hull_files(mesh: trimesh.Trimesh, key: str, root: Path | None = None) -> tuple[Path, list[Path]]:
    """Return (visual mesh path, convex hull paths) for a mesh, building the cache entry when
    it is missing or invalid."""
    root = Path(root) if root is not None else cache_root()
    entry = root / "hulls" / f"{key}-{mesh_hash(mesh)}"
    hulls = _valid_entry(entry)
    if hulls is not None:
        return entry / "visual.obj", hulls
    if entry.exists():
        shutil.rmtree(entry)
    try:
        entry.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=entry.parent, prefix=f".{key}-"))
    except OSError as e:
        raise CacheNotWritable(
            f"the hull cache {root} cannot be written ({e.strerror or e}: {e.filename or entry.parent}); "
            "set TAC_MANISKILL_CACHE to a writable folder (default ~/.cache/tac_maniskill)"
        ) from None
    try:
        files = {}
        mesh.export(tmp / "visual.obj")
        files["visual.obj"] = _sha256(tmp / "visual.obj")
        names = []
        for i, hull in enumerate(decompose(mesh)):
            name = f"hull_{i:03d}.obj"
            hull.export(tmp / name)
            files[name] = _sha256(tmp / name)
            names.append(name)
        (tmp / MANIFEST).write_text(json.dumps({"key": key, "files": files, "hulls": names}, indent=1))
        try:
            tmp.rename(entry)
        except OSError:  # another process finished the same entry first
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    hulls = _valid_entry(entry)
    if hulls is None:
        raise RuntimeError(f"hull cache entry {entry} is invalid right after building it")
    return entry / "visual.obj", hulls
