#!/usr/bin/env python3
"""Outside reference for knitd's geodesic field: exact polyhedral geodesic distances by PyPI
`gdist` (Kirsanov's implementation of the exact MMP algorithm; it needs numpy<2).

Usage: gdist_field.py INPUT.json OUTPUT.json

INPUT.json holds {"vertices": [[x, y, z], ...], "triangles": [[a, b, c], ...],
"source": {...}, "subdivide": K} with the source in knitd's own terms, resolved here
independently of knitd:
  {"kind": "vertices", "chain": [i, j, ...]}          a chain of vertices joined by edges
  {"kind": "boundary"}                                 every boundary edge
  {"kind": "point", "point": [x, y, z]}               the boundary point nearest to it
  {"kind": "plane", "point": [...], "normal": [...]}  the mesh's crossing with the plane

gdist only takes vertices as sources, so the mesh is refined without changing its surface:
a point inside an edge becomes a vertex by splitting the edge, a plane crossing becomes a chain
of edges by splitting the crossed edges, and every source edge is split into K pieces so that
the distance to its vertices approaches the distance to the curve (within half a piece).
OUTPUT.json gets {"distance": [...]} for the input's vertices (unsigned), the refinement's
figures and the seconds gdist took (`knitd bench field` prints them beside knitd's).
"""
import json
import math
import sys
import time

try:
    import numpy as np
    import gdist
except ImportError as exc:  # pragma: no cover - reported to the calling test
    sys.stderr.write(
        "the outside geodesic reference needs numpy<2 and gdist: "
        'python3 -m pip install "numpy<2" gdist (%s)\n' % exc
    )
    sys.exit(3)


class Mesh:
    """A triangle list with an edge -> faces map that supports splitting edges."""

    def __init__(self, vertices, triangles):
        self.v = [tuple(map(float, p)) for p in vertices]
        self.f = [list(map(int, t)) for t in triangles]
        self.edges = {}
        for i, t in enumerate(self.f):
            for k in range(3):
                self.edges.setdefault(key(t[k], t[(k + 1) % 3]), []).append(i)

    def split(self, a, b, t):
        """Splits edge a-b at a + t (b - a); returns the new vertex."""
        pa, pb = self.v[a], self.v[b]
        m = len(self.v)
        self.v.append(tuple(pa[i] + t * (pb[i] - pa[i]) for i in range(3)))
        for fi in self.edges.pop(key(a, b)):
            face = self.f[fi]
            k = next(k for k in range(3) if {face[k], face[(k + 1) % 3]} == {a, b})
            x, y, c = face[k], face[(k + 1) % 3], face[(k + 2) % 3]
            gi = len(self.f)
            self.f[fi] = [x, m, c]
            self.f.append([m, y, c])
            faces = self.edges[key(y, c)]
            faces[faces.index(fi)] = gi
            self.edges.setdefault(key(x, m), []).append(fi)
            self.edges.setdefault(key(m, y), []).append(gi)
            self.edges.setdefault(key(m, c), []).extend([fi, gi])
        return m

    def subdivide(self, a, b, pieces):
        """Splits edge a-b into `pieces` equal parts; returns the vertices along it."""
        chain = [a]
        for i in range(pieces - 1):
            a = self.split(a, b, 1.0 / (pieces - i))
            chain.append(a)
        chain.append(b)
        return chain

    def boundary_edges(self):
        return sorted(e for e, faces in self.edges.items() if len(faces) == 1)


def key(a, b):
    return (a, b) if a < b else (b, a)


def resolve(mesh, source, pieces):
    """The source as mesh vertices (refining the mesh where needed)."""
    kind = source["kind"]
    if kind == "vertices":
        chain = source["chain"]
        out = set(chain)
        for a, b in zip(chain, chain[1:]):
            if a != b:
                out.update(mesh.subdivide(a, b, pieces))
        return sorted(out)
    if kind == "boundary":
        out = set()
        for a, b in mesh.boundary_edges():
            out.update(mesh.subdivide(a, b, pieces))
        return sorted(out)
    if kind == "point":
        target = source["point"]
        best = None
        for a, b in mesh.boundary_edges():
            pa, pb = mesh.v[a], mesh.v[b]
            ab = [pb[i] - pa[i] for i in range(3)]
            t = sum((target[i] - pa[i]) * ab[i] for i in range(3)) / sum(c * c for c in ab)
            t = min(1.0, max(0.0, t))
            d = math.dist(target, [pa[i] + t * ab[i] for i in range(3)])
            if best is None or d < best[0]:
                best = (d, a, b, t)
        _, a, b, t = best
        if t <= 1e-9:
            return [a]
        if t >= 1.0 - 1e-9:
            return [b]
        return [mesh.split(a, b, t)]
    if kind == "plane":
        point, normal = source["point"], source["normal"]
        norm = math.sqrt(sum(c * c for c in normal))
        unit = [c / norm for c in normal]
        side = lambda v: sum((mesh.v[v][i] - point[i]) * unit[i] for i in range(3))
        on = {v for v in range(len(mesh.v)) if side(v) == 0.0}
        for a, b in sorted(mesh.edges):
            sa, sb = side(a), side(b)
            if sa != 0.0 and sb != 0.0 and (sa < 0.0) != (sb < 0.0):
                on.add(mesh.split(a, b, sa / (sa - sb)))
        # Splitting every crossed edge leaves each crossing segment as an edge between two
        # vertices on the plane.
        out = set(on)
        for a, b in sorted(e for e in mesh.edges if e[0] in on and e[1] in on):
            out.update(mesh.subdivide(a, b, pieces))
        return sorted(out)
    raise SystemExit("unknown source kind %r" % kind)


def main():
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    with open(sys.argv[1]) as f:
        data = json.load(f)
    mesh = Mesh(data["vertices"], data["triangles"])
    n = len(mesh.v)
    sources = resolve(mesh, data["source"], int(data.get("subdivide", 8)))
    start = time.perf_counter()
    distance = gdist.compute_gdist(
        np.array(mesh.v, dtype=np.float64),
        np.array(mesh.f, dtype=np.int32),
        source_indices=np.array(sources, dtype=np.int32),
        target_indices=np.arange(n, dtype=np.int32),
    )
    seconds = time.perf_counter() - start
    with open(sys.argv[2], "w") as f:
        json.dump(
            {
                "distance": [float(d) for d in distance],
                "source_vertices": len(sources),
                "refined_vertices": len(mesh.v),
                "refined_triangles": len(mesh.f),
                "seconds": seconds,
            },
            f,
        )


if __name__ == "__main__":
    main()
