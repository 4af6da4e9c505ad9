"""A self-contained, offline, interactive 3D page of one reconstructed scene (plotly, its bundled plotly.js inlined):
cameras as frustums, the sparse and the fused points (subsampled), the mesh (decimated)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from reconbench.reconstruct.run import read_colored_ply


def _rgb(c: np.ndarray) -> list[str]:
    c = np.clip(np.round(np.asarray(c) * 255), 0, 255).astype(int)
    return [f"rgb({r},{g},{b})" for r, g, b in c]


def frustum_lines(cams: list[dict], size: float) -> tuple[list, list, list]:
    """x, y, z line coordinates (None-separated) of a pyramid per camera (K, E at the depth size, as
    depth/cameras.json stores them), `size` deep."""
    xs, ys, zs = [], [], []
    for c in cams:
        K, E = np.array(c["K"]), np.array(c["E"])
        w, h = 2 * K[0, 2] + 1, 2 * K[1, 2] + 1
        corners = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], float) @ np.linalg.inv(K).T * size
        R, t = E[:3, :3], E[:3, 3]
        world = (corners - t) @ R
        C = -R.T @ t
        for a, b in ((C, world[0]), (C, world[1]), (C, world[2]), (C, world[3]), (world[0], world[1]),
                     (world[1], world[2]), (world[2], world[3]), (world[3], world[0])):
            xs += [a[0], b[0], None]
            ys += [a[1], b[1], None]
            zs += [a[2], b[2], None]
    return xs, ys, zs


def scene_page(rec_dir: Path, out_html: Path, title: str, max_points: int = 40000, max_triangles: int = 40000) -> bool:
    """Write the page for the reconstruction folder `rec_dir`; False (nothing written) if it has nothing to show."""
    import open3d as o3d
    import plotly.graph_objects as go

    rec_dir = Path(rec_dir)
    traces = []
    rng = np.random.default_rng(0)
    extent = 1.0
    for name, label, size in (("sparse.ply", "sparse points", 2), (None, "fused points", 1.5)):
        path = rec_dir / name if name else next(iter(sorted(rec_dir.glob("fused_*.ply"))), None)
        if path is None or not path.is_file():
            continue
        p, c = read_colored_ply(path)
        if not len(p):
            continue
        if len(p) > max_points:
            k = rng.choice(len(p), max_points, replace=False)
            p, c = p[k], c[k]
        extent = float(np.linalg.norm(np.percentile(p, 98, 0) - np.percentile(p, 2, 0))) or extent
        traces.append(go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="markers", name=label,
                                   marker={"size": size, "color": _rgb(c)}, visible=True if name is None else "legendonly"))
    if (rec_dir / "mesh.ply").is_file():
        mesh = o3d.io.read_triangle_mesh(str(rec_dir / "mesh.ply"))
        if len(mesh.triangles) > max_triangles:
            mesh = mesh.simplify_quadric_decimation(max_triangles)
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
        if len(f):
            vc = _rgb(np.asarray(mesh.vertex_colors)) if mesh.has_vertex_colors() else None
            traces.append(go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2], name="mesh",
                                    vertexcolor=vc, color=None if vc else "lightgrey", visible="legendonly",
                                    showlegend=True))
    cams_file = rec_dir / "depth" / "cameras.json"
    if cams_file.is_file():
        xs, ys, zs = frustum_lines(json.loads(cams_file.read_text())["views"], 0.05 * extent)
        traces.append(go.Scatter3d(x=xs, y=ys, z=zs, mode="lines", name="cameras", line={"color": "red", "width": 3}))
    if not traces:
        return False
    fig = go.Figure(traces)
    fig.update_layout(title=title, scene={"aspectmode": "data"}, margin={"l": 0, "r": 0, "t": 40, "b": 0},
                      legend={"itemclick": "toggle"})
    out_html.parent.mkdir(parents=True, exist_ok=True)
    fig.write_html(str(out_html), include_plotlyjs=True, full_html=True, config={"displaylogo": False})
    return True
