"""Closed surfaces as particle geometry: loading, inside/outside and distance to the surface.

A :class:`Shape` is a closed surface of simplices: triangles in 3D (from an STL, OBJ or PLY
file, read and checked by trimesh), segments in 2D (a polygon, or the section of a 3D mesh
by an axis plane).  Lattice sampling (inside, and the distance to the surface) runs in
kernels, :mod:`.sampler`; here, vectorised numpy on candidate pairs found by binning:

* :meth:`Shape.inside` -- the winding number of the surface round the point, counted on a
  vertical ray (the last axis): each crossing above the point adds the sign of the surface's
  outward normal along the ray (+1 leaving a solid, -1 entering one).  A point is inside iff
  the sum is positive: for one closed surface that is the parity rule (an odd number of
  crossings above), and where closed shells overlap (two cubes in one file, a self-overlapping
  watertight mesh) the point is inside their union -- parity would count an overlap as
  outside; a cavity is a shell facing into itself (-1 inside it).  Surfaces are oriented
  outward when loaded (triangles counter-clockwise seen from outside: each body wound
  consistently by trimesh, a whole surface of negative volume turned; polygons
  counter-clockwise; a mesh section by the normals of the cut faces).  The ray's horizontal position is nudged by 1e-7 of the bin
  size along an irrational direction so that it never passes exactly through an edge or a
  vertex (a lattice column through the diagonal of a box face would otherwise count twice).
  It is exact for any watertight surface and costs O(points + crossings) after binning, which
  is why it is used instead of trimesh's ``contains`` (that one needs the optional rtree or
  embree packages and casts one ray per point).  It carves fluid blocks (points anywhere).
"""
import math
import os

import numpy as np

from ..errors import SceneError

# the ray's nudge: irrational, tiny against the bin size
_NUDGE = np.array([0.7071067811865476, 0.5773502691896258]) * 1e-7
# candidate pairs handled at once (memory: ~100 bytes each)
_CHUNK = 4_000_000


class Shape:
    """A closed surface of ``simplices`` (S, d, d): S triangles (3D) or segments (2D)."""

    def __init__(self, simplices, label=""):
        self.s = np.asarray(simplices, np.float64)
        self.dim = self.s.shape[-1]
        if self.signed_measure() < 0.0:
            # turned inside out as a whole (clockwise, inward normals): the winding number
            # counts on outward normals
            self.s = self.s[:, ::-1].copy()
        self.label = label
        self.lattice_volume = None  # inside sites x l0^d, once sampled on a scene's lattice
        self.released = np.zeros((0, self.dim))  # inside sites left to the fluid (volume match)
        self.lo = self.s.reshape(-1, self.dim).min(0)
        self.hi = self.s.reshape(-1, self.dim).max(0)

    def signed_measure(self):
        """Enclosed area (2D) or volume (3D) by the divergence theorem: positive when the
        simplices are oriented outward."""
        if self.dim == 2:
            a, b = self.s[:, 0], self.s[:, 1]
            return 0.5 * float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
        return float(np.sum(np.linalg.det(self.s))) / 6.0

    # ---- inside / outside --------------------------------------------------------------
    def inside(self, points, cell):
        """Boolean mask of ``points`` (N, d) strictly inside the surface (``cell``: the bin size,
        about the particle spacing)."""
        pts = np.asarray(points, np.float64)
        out = np.zeros(len(pts), bool)
        if not len(pts):
            return out
        # columns: points with the same horizontal position (to 1e-9 of a bin) share a ray
        h = np.rint((pts[:, :-1] - pts[:, :-1].min(0)) / (1e-9 * cell)).astype(np.int64)
        hkey = h[:, 0]
        if h.shape[1] > 1:
            hkey = hkey * (int(h[:, 1].max()) + 1) + h[:, 1]
        _, first, inv = np.unique(hkey, return_index=True, return_inverse=True)
        inv = inv.reshape(-1)
        cols = pts[first, :-1]
        q = cols + _NUDGE[: self.dim - 1] * cell
        col, z, sign = self._crossings(q, cell)
        if not len(col):
            return out
        # crossings sorted by (column, height); a point's winding number is the sum of the
        # signs of the crossings above it
        zlo = min(float(self.lo[-1]), float(pts[:, -1].min())) - cell
        scale = 0.5 / (max(float(self.hi[-1]), float(pts[:, -1].max())) - zlo + cell)
        key = col + (z - zlo) * scale
        order = np.argsort(key, kind="stable")
        key = key[order]
        total = np.concatenate([[0], np.cumsum(sign[order])])
        end = np.searchsorted(key, np.arange(len(cols)) + 1.0)
        here = np.searchsorted(key, inv + (pts[:, -1] - zlo) * scale, side="right")
        return (total[end[inv]] - total[here]) > 0

    def _crossings(self, q, cell):
        """(column index, height, sign of the outward normal's last component) of every
        crossing of the vertical lines at ``q`` (C, d-1)."""
        d = self.dim
        h = self.s[:, :, :-1]                  # projections (S, d, d-1)
        blo, bhi = h.min(1), h.max(1)
        cols_out, z_out, sign_out = [], [], []
        for sidx, cidx in _pairs(blo, bhi, q, cell):
            pq = q[cidx]
            tri = self.s[sidx]
            if d == 2:
                a, b = tri[:, 0], tri[:, 1]
                dx = b[:, 0] - a[:, 0]
                ok = dx != 0.0
                t = np.where(ok, (pq[:, 0] - a[:, 0]) / np.where(ok, dx, 1.0), -1.0)
                hit = ok & (t >= 0.0) & (t < 1.0)
                zc = a[:, 1] + t * (b[:, 1] - a[:, 1])
                # a counter-clockwise edge a -> b has the outward normal (dy, -dx)
                sg = -np.sign(dx)
            else:
                a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
                area = _cross2(b[:, :2] - a[:, :2], c[:, :2] - a[:, :2])
                ok = area != 0.0
                safe = np.where(ok, area, 1.0)
                w0 = _cross2(b[:, :2] - pq, c[:, :2] - pq) / safe
                w1 = _cross2(c[:, :2] - pq, a[:, :2] - pq) / safe
                w2 = 1.0 - w0 - w1
                hit = ok & (w0 > 0.0) & (w1 > 0.0) & (w2 > 0.0)
                zc = w0 * a[:, 2] + w1 * b[:, 2] + w2 * c[:, 2]
                # counter-clockwise seen from outside: the normal's z has the sign of the
                # projected area
                sg = np.sign(area)
            cols_out.append(cidx[hit])
            z_out.append(zc[hit])
            sign_out.append(sg[hit].astype(np.int64))
        if not cols_out:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64)
        return np.concatenate(cols_out), np.concatenate(z_out), np.concatenate(sign_out)

def _cross2(u, v):
    return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]


def _pairs(blo, bhi, pts, cell):
    """Chunks (simplex indices, point indices) of every point inside each simplex's box
    [blo, bhi] (S, k) -- points (N, k) binned on a grid of side ``cell``."""
    origin = pts.min(0)
    nb = np.floor((pts.max(0) - origin) / cell).astype(np.int64) + 1
    pbin = np.minimum(np.floor((pts - origin) / cell).astype(np.int64), nb - 1)
    flat = np.ravel_multi_index(tuple(pbin.T), tuple(nb))
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=int(np.prod(nb)))
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    b0 = np.clip(np.floor((blo - origin) / cell).astype(np.int64), 0, nb - 1)
    b1 = np.clip(np.floor((bhi - origin) / cell).astype(np.int64), 0, nb - 1)
    live = np.all((bhi >= origin) & (blo <= origin + nb * cell), axis=1)
    sids = np.flatnonzero(live)
    ext = (b1 - b0 + 1)[sids]
    nbins = np.prod(ext, axis=1)
    i = 0
    while i < len(sids):
        # as many simplices as keep the bin pairs of one chunk bounded
        j = i + max(1, int(np.searchsorted(np.cumsum(nbins[i:]), _CHUNK)))
        s = np.repeat(sids[i:j], nbins[i:j])
        local = np.arange(len(s)) - np.repeat(np.cumsum(nbins[i:j]) - nbins[i:j], nbins[i:j])
        e = ext[i:j].repeat(nbins[i:j], axis=0)
        bins = b0[s] + _unravel(local, e)
        fb = np.ravel_multi_index(tuple(bins.T), tuple(nb))
        n = counts[fb]
        keep = n > 0
        s, fb, n = s[keep], fb[keep], n[keep]
        sp = np.repeat(s, n)
        local = np.arange(len(sp)) - np.repeat(np.cumsum(n) - n, n)
        pidx = order[np.repeat(start[fb], n) + local]
        p = pts[pidx]
        inbox = np.all((p >= blo[sp]) & (p <= bhi[sp]), axis=1)
        yield sp[inbox], pidx[inbox]
        i = j


def _unravel(local, ext):
    """Row-wise unravel of ``local`` into the per-row shapes ``ext`` (R, k), C order."""
    out = np.empty_like(ext)
    rem = local.copy()
    for a in range(ext.shape[1] - 1, -1, -1):
        out[:, a] = rem % ext[:, a]
        rem //= ext[:, a]
    return out


# ---- loading -------------------------------------------------------------------------------
def _not_a_mesh_file(path, ext):
    """Why ``path`` cannot be an STL or PLY file by its first bytes and size, or None: a
    binary STL is an 80-byte header, a triangle count N and 50 bytes per triangle; an ASCII
    one begins with 'solid'; a PLY with 'ply'."""
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(84)
    if ext == "ply":
        return None if head[:3] == b"ply" else "it does not begin with 'ply'"
    if ext != "stl":
        return None
    if len(head) == 84 and 84 + 50 * int.from_bytes(head[80:84], "little") == size:
        return None
    if head.lstrip()[:5].lower() == b"solid":
        return None
    n = int.from_bytes(head[80:84], "little") if len(head) == 84 else 0
    return (f"{size} bytes: neither a binary STL (84 + 50 x {n} triangles = {84 + 50 * n} bytes) nor an ASCII "
            f"one (beginning with 'solid')")


def rotation(degrees):
    """Rotation matrix of rotations about x, then y, then z, by ``degrees`` (3,)."""
    rx, ry, rz = (math.radians(a) for a in degrees)
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


AXES = ("x", "y", "z")


def load_mesh_file(path, where):
    """A watertight trimesh from ``path``; :class:`SceneError` naming ``where`` otherwise."""
    try:
        import trimesh
    except ImportError:
        raise SceneError(f"{where}: mesh files need trimesh: pip install trimesh") from None
    if not os.path.isfile(path):
        raise SceneError(f"{where}: file {path!r} not found")
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in ("stl", "obj", "ply"):
        raise SceneError(f"{where}: file {path!r}: expected an .stl, .obj or .ply mesh")
    bad = _not_a_mesh_file(path, ext)
    if bad:
        raise SceneError(f"{where}: {path!r} is not an .{ext} mesh ({bad})")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except ImportError as exc:  # a reader of trimesh's that needs an optional package
        raise SceneError(f"{where}: cannot read {path!r}: trimesh needs the package {exc.name!r} for it "
                         f"(pip install {exc.name})") from None
    except Exception as exc:  # trimesh raises many kinds on a corrupt file
        raise SceneError(f"{where}: cannot read {path!r} as a mesh ({type(exc).__name__}: {exc})") from None
    if isinstance(mesh, trimesh.Trimesh) and len(mesh.vertices):
        finite = np.isfinite(mesh.vertices).all(axis=1)
        if not finite.all():
            k = int(np.flatnonzero(~finite)[0])
            raise SceneError(f"{where}: {path!r} has {int((~finite).sum())} vertices with non-finite coordinates "
                             f"(e.g. vertex {k}: {mesh.vertices[k].tolist()}); fix the file")
        mesh.process()
    if not isinstance(mesh, trimesh.Trimesh) or not len(mesh.faces):
        raise SceneError(f"{where}: {path!r} holds no triangles")
    if not mesh.is_watertight:
        from trimesh import grouping

        open_edges = len(grouping.group_rows(mesh.edges_sorted, require_count=1))
        raise SceneError(f"{where}: {path!r} is not watertight ({open_edges} open edges, "
                         f"{len(mesh.faces)} triangles): the solid's inside is undefined; close the mesh")
    # each body's triangles wound consistently (the winding number, Shape.inside, counts on
    # it), the whole file turned outward if inside out; not body by body: a body facing
    # into itself is a cavity (a container given as one mesh)
    mesh.fix_normals(multibody=False)
    return mesh


def shape_of(item, dim, scene_dir, where):
    """The closed surface of a ``[[wall]]``/``[[fluid]]`` entry of type ``mesh``, transformed
    (scale, then rotate about x, y, z, then translate) into scene coordinates."""
    if item.vertices is not None or (item.file and item.file.lower().endswith(".csv")):
        if dim != 2:
            raise SceneError(f"{where}: a polygon (vertices or a .csv file) is 2D only; a 3D scene takes "
                             f"an .stl, .obj or .ply file")
        pts = np.asarray(item.vertices if item.vertices is not None else
                         _read_polygon_csv(os.path.join(scene_dir, item.file), where), np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
            raise SceneError(f"{where}: a polygon needs at least 3 vertices [x, y]")
        rz = item.rotate[-1] if item.rotate else 0.0
        if item.rotate and (len(item.rotate) != 1):
            raise SceneError(f"{where}.rotate = {item.rotate}: a 2D polygon turns about z only: give [degrees]")
        c, s = math.cos(math.radians(rz)), math.sin(math.radians(rz))
        pts = pts * item.scale @ np.array([[c, s], [-s, c]])
        pts = pts + np.asarray(item.translate or [0.0, 0.0])
        seg = np.stack([pts, np.roll(pts, -1, axis=0)], 1)
        crossing = _self_crossing(seg)
        if crossing is not None:
            i, j = crossing
            raise SceneError(f"{where}: the polygon crosses itself (edge {i}: {seg[i].tolist()} and edge {j}: "
                             f"{seg[j].tolist()}); give its vertices in order round its outline")
        return Shape(seg, where)   # a clockwise outline is turned there
    mesh = load_mesh_file(os.path.join(scene_dir, item.file), where)
    rot = item.rotate or [0.0, 0.0, 0.0]
    if len(rot) != 3:
        raise SceneError(f"{where}.rotate = {rot}: a mesh turns about x, y and z: give [rx, ry, rz] in degrees")
    v = mesh.vertices * item.scale @ rotation(rot).T
    if dim == 3:
        v = v + np.asarray(item.translate or [0.0, 0.0, 0.0])
        return Shape(v[mesh.faces], where)
    # 2D: the section by the plane <axis> = <at>; the other two axes, in order, become x, y
    if item.section_axis is None:
        raise SceneError(f"{where}: a 3D mesh in a 2D scene needs section_axis and section_at (the plane "
                         f"that cuts it)")
    import trimesh

    a = AXES.index(item.section_axis)
    normal = np.zeros(3)
    normal[a] = 1.0
    origin = np.zeros(3)
    origin[a] = item.section_at
    moved = trimesh.Trimesh(v, mesh.faces, process=False)
    seg, faces = trimesh.intersections.mesh_plane(moved, normal, origin, return_faces=True)
    if not len(seg):
        raise SceneError(f"{where}: the plane {item.section_axis} = {item.section_at} misses the mesh "
                         f"(it spans {item.section_axis} = {v[:, a].min():.6g}..{v[:, a].max():.6g})")
    keep = [k for k in range(3) if k != a]
    seg2 = seg[:, :, keep] + np.asarray(item.translate or [0.0, 0.0])
    # each segment turned so that its outward normal (dy, -dx) follows its face's normal
    n2 = moved.face_normals[faces][:, keep]
    d = seg2[:, 1] - seg2[:, 0]
    flip = d[:, 1] * n2[:, 0] - d[:, 0] * n2[:, 1] < 0.0
    seg2[flip] = seg2[flip, ::-1]
    return Shape(seg2, where)



def _self_crossing(seg):
    """(i, j) of the first two non-adjacent edges of a closed polygon that intersect, or None
    (all pairs at once: polygons are given by hand, a few hundred vertices at most)."""
    n = len(seg)
    if n < 4:
        return None
    a, b = seg[:, 0], seg[:, 1]
    i, j = np.triu_indices(n, 2)
    keep = ~((i == 0) & (j == n - 1))          # the closing edge meets the first at a vertex
    i, j = i[keep], j[keep]

    def orient(p, q, r):
        u, w = q - p, r - p
        return np.sign(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0])

    d1, d2 = orient(a[j], b[j], a[i]), orient(a[j], b[j], b[i])
    d3, d4 = orient(a[i], b[i], a[j]), orient(a[i], b[i], b[j])
    hit = np.flatnonzero((d1 * d2 < 0) & (d3 * d4 < 0))
    return (int(i[hit[0]]), int(j[hit[0]])) if len(hit) else None


def _read_polygon_csv(path, where):
    if not os.path.isfile(path):
        raise SceneError(f"{where}: file {path!r} not found")
    try:
        data = np.loadtxt(path, delimiter=",", ndmin=2, comments="#")
    except ValueError:
        try:
            data = np.loadtxt(path, delimiter=",", ndmin=2, comments="#", skiprows=1)
        except ValueError as exc:
            raise SceneError(f"{where}: {path!r}: expected two columns x, y of numbers ({exc})") from None
    if data.shape[1] != 2:
        raise SceneError(f"{where}: {path!r}: expected two columns x, y, found {data.shape[1]}")
    return data
