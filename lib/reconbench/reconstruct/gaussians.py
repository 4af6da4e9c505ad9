"""Per-scene 3D Gaussians from a fused cloud, the standard 3DGS PLY, and novel views along a camera path.

- `init_gaussians`: one isotropic Gaussian per (subsampled) fused point: mean = point, SH degree-0 colour
  `f_dc = (rgb - 0.5) / C0`, log-scale of the mean distance to its 3 nearest neighbours, a fixed opacity
  (stored as its logit), identity rotation. Not fitted to the views (see `ReconstructConfig.splat_max`).
- `write_splat_ply` / `read_splat_ply`: the INRIA 3D Gaussian Splatting layout (binary little-endian, float32
  x y z nx ny nz f_dc_0..2 opacity scale_0..2 rot_0..3), which common splat viewers open.
- `camera_path`: a smooth path through the input cameras (cubic spline of the centres over chord length,
  periodic when the cameras go round, Slerp of the rotations); `render_path` draws it with the shared
  rasterizer (reconbench.render, pure PyTorch on the CPU); `write_mp4` encodes the frames (imageio-ffmpeg).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from reconbench.atomic import atomic_path, write_json

SH_C0 = 0.28209479177387814
PLY_PROPERTIES = ("x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
                  "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3")


def init_gaussians(points: np.ndarray, colors: np.ndarray, max_gaussians: int, opacity: float,
                   seed: int = 0) -> dict[str, np.ndarray]:
    """Gaussians of a coloured cloud, at most `max_gaussians` (a seeded random subset beyond that).

    points (P, 3), colors (P, 3) in [0, 1] -> {"means" (N, 3), "f_dc" (N, 3), "opacity" (N,) logit,
    "log_scales" (N, 3) natural log of the world-unit scale, "rots" (N, 4) (w, x, y, z)}, float32.
    The scale is the mean distance to the 3 nearest other points of the kept subset, floored at 1e-7 of
    the cloud's extent (duplicate points) and capped at 3x its median (stray points would be big blobs
    across the novel views, and slow to rasterize).
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, np.float64).reshape(-1, 3)
    colors = np.asarray(colors, np.float64).reshape(-1, 3)
    if len(points) > max_gaussians:
        keep = np.sort(np.random.default_rng(seed).choice(len(points), max_gaussians, replace=False))
        points, colors = points[keep], colors[keep]
    n = len(points)
    if n < 2:
        raise ValueError(f"{n} point(s): need at least 2 for nearest-neighbour scales")
    k = min(3, n - 1)
    dist, _ = cKDTree(points).query(points, k=k + 1)
    d = np.asarray(dist, np.float64).reshape(n, k + 1)[:, 1:].mean(1)
    extent = float(np.linalg.norm(points.max(0) - points.min(0))) or 1.0
    d = np.clip(d, 1e-7 * extent, 3 * max(float(np.median(d)), 1e-7 * extent))
    p = float(np.clip(opacity, 1e-4, 1 - 1e-4))
    return {
        "means": points.astype(np.float32),
        "f_dc": ((np.clip(colors, 0, 1) - 0.5) / SH_C0).astype(np.float32),
        "opacity": np.full(n, math.log(p / (1 - p)), np.float32),
        "log_scales": np.repeat(np.log(d)[:, None], 3, 1).astype(np.float32),
        "rots": np.tile(np.array([1, 0, 0, 0], np.float32), (n, 1)),
    }


def write_splat_ply(path: str | Path, g: dict[str, np.ndarray]) -> None:
    """`g` (as `init_gaussians` returns) as a 3DGS PLY: one float32 vertex property per `PLY_PROPERTIES`
    entry, in that order; normals are zero (as the INRIA code writes them). Written atomically."""
    n = len(g["means"])
    cols = np.concatenate([g["means"], np.zeros((n, 3)), g["f_dc"], g["opacity"].reshape(n, 1),
                           g["log_scales"], g["rots"]], 1).astype("<f4")
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property float {p}" for p in PLY_PROPERTIES] + ["end_header"]
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(("\n".join(header) + "\n").encode("ascii") + np.ascontiguousarray(cols).tobytes())


def read_splat_ply(path: str | Path) -> tuple[list[str], np.ndarray]:
    """(vertex property names in file order, values (N, len(names)) float32) of a binary little-endian PLY
    whose vertex properties are all float (the 3DGS layout)."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii").splitlines()
    if lines[0] != "ply" or lines[1] != "format binary_little_endian 1.0":
        raise ValueError(f"{path}: not a binary little-endian PLY")
    n, names = 0, []
    for ln in lines[2:]:
        parts = ln.split()
        if parts[:2] == ["element", "vertex"]:
            n = int(parts[2])
        elif parts[:1] == ["property"]:
            if parts[1] != "float":
                raise ValueError(f"{path}: property {parts[-1]} is {parts[1]}, expected float")
            names.append(parts[2])
    vals = np.frombuffer(data, "<f4", count=n * len(names), offset=end).reshape(n, len(names))
    return names, vals


# ----------------------------------------------------------------------------- camera path

def camera_path(R: np.ndarray, C: np.ndarray, n_frames: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """A smooth path through cameras in the given order.

    R (V, 3, 3) world-to-camera rotations, C (V, 3) camera centres, V >= 2 -> (R (F, 3, 3), C (F, 3),
    closed). Centres: cubic spline over the cumulative chord length (periodic when the gap from the last
    camera back to the first is at most 1.5x the median step, i.e. the cameras go round; natural
    otherwise); rotations: Slerp between the cameras at the same knots. Frame 0 is camera 0's pose; an
    open path ends at the last camera, a closed one stops one step short of coming back to the first.
    """
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation, Slerp

    R = np.asarray(R, np.float64).reshape(-1, 3, 3)
    C = np.asarray(C, np.float64).reshape(-1, 3)
    if len(C) < 2:
        raise ValueError(f"camera_path: {len(C)} camera(s), need at least 2")
    steps = np.linalg.norm(np.diff(C, axis=0), axis=1)
    keep = np.concatenate([[True], steps > 1e-9 * max(float(steps.max()), 1e-12)])   # repeated centres
    R, C = R[keep], C[keep]
    if len(C) < 2:
        C = np.stack([C[0], C[0] + 1e-6])   # all cameras at one point: a still path
        R = np.stack([R[0], R[0]])
    steps = np.linalg.norm(np.diff(C, axis=0), axis=1)
    back = float(np.linalg.norm(C[0] - C[-1]))
    closed = len(C) >= 3 and back <= 1.5 * float(np.median(steps))
    rots = Rotation.from_matrix(R)
    if closed:
        knots = np.concatenate([[0.0], np.cumsum(np.append(steps, back))])
        pos = CubicSpline(knots, np.vstack([C, C[:1]]), bc_type="periodic")
        slerp = Slerp(knots, Rotation.from_matrix(np.concatenate([R, R[:1]])))
        s = np.linspace(0.0, knots[-1], n_frames, endpoint=False)
    else:
        knots = np.concatenate([[0.0], np.cumsum(steps)])
        pos = CubicSpline(knots, C, bc_type="natural")
        slerp = Slerp(knots, rots)
        s = np.linspace(0.0, knots[-1], n_frames)
    Cp = pos(s)
    Rp = slerp(s).as_matrix()
    Cp[0], Rp[0] = C[0], R[0]     # exactly the first camera (spline round-off)
    return Rp, Cp, closed


def tour_order(C: np.ndarray) -> np.ndarray:
    """Order (V,) int of camera centres C (V, 3) for a path from camera 0: a greedy nearest-neighbour tour
    shortened by 2-opt (segment reversals) with the start fixed and the end free, so that an unordered photo
    collection does not zigzag; cameras round an object come out in ring order, a line of them end to end."""
    C = np.asarray(C, np.float64).reshape(-1, 3)
    n = len(C)
    D = np.linalg.norm(C[:, None] - C[None], axis=-1)
    left = list(range(1, n))
    order = [0]
    while left:
        order.append(left.pop(int(np.argmin(D[order[-1], left]))))
    improved = True
    while improved:
        improved = False
        for i in range(1, n - 1):
            for j in range(i + 1, n):
                a, b, c = order[i - 1], order[i], order[j]
                gain = D[a, b] - D[a, c]
                if j + 1 < n:
                    gain += D[c, order[j + 1]] - D[b, order[j + 1]]
                if gain > 1e-12 * D.max():
                    order[i:j + 1] = order[i:j + 1][::-1]
                    improved = True
    return np.array(order, np.int64)


def path_intrinsics(width: int, height: int, K: np.ndarray, long_side: int) -> tuple[int, int, np.ndarray]:
    """(W, H, K') of a camera (OpenCV K (3, 3), pixel centres at integers) scaled so its long side is about
    `long_side`, W and H even (H.264 with yuv420p needs them even)."""
    s = long_side / max(width, height)
    W, H = max(2, 2 * round(width * s / 2)), max(2, 2 * round(height * s / 2))
    sx, sy = W / width, H / height
    Kp = np.array(K, np.float64).copy()
    Kp[0, 0] *= sx
    Kp[1, 1] *= sy
    Kp[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    Kp[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return W, H, Kp


def render_path(g: dict[str, np.ndarray], R: np.ndarray, C: np.ndarray, K: np.ndarray, width: int,
                height: int, batch: int = 1) -> np.ndarray:
    """RGB frames (F, H, W, 3) uint8 of the Gaussians `g` seen from poses R (F, 3, 3) world-to-camera,
    centres C (F, 3), with OpenCV intrinsics K (3, 3) (integer pixel centres) at width x height, on black.
    A pixel stops compositing at 1% transmittance (the rasterizer's default 1e-4 changes the frames by about
    1/255 on average and costs 25% more time on the CPU)."""
    import torch

    from reconbench.render import RasterConfig, rasterize

    means = torch.from_numpy(g["means"]).float()
    quats = torch.from_numpy(g["rots"]).float()
    scales = torch.from_numpy(np.exp(g["log_scales"])).float()
    opac = torch.sigmoid(torch.from_numpy(g["opacity"]).float())
    rgb = torch.from_numpy(np.clip(g["f_dc"] * SH_C0 + 0.5, 0, 1)).float()
    Kr = np.array(K, np.float64).copy()
    Kr[:2, 2] += 0.5      # the rasterizer puts pixel (u, v)'s centre at (u + 0.5, v + 0.5)
    frames = []
    cfg = RasterConfig(backend="torch", transmittance_min=1e-2)
    for i in range(0, len(R), batch):
        Rb = np.asarray(R[i:i + batch], np.float64)
        V = np.tile(np.eye(4), (len(Rb), 1, 1))
        V[:, :3, :3] = Rb
        V[:, :3, 3] = -np.einsum("fij,fj->fi", Rb, C[i:i + batch])
        with torch.no_grad():
            img, _, _ = rasterize(means, quats, scales, opac, rgb, torch.from_numpy(V).float(),
                                  torch.from_numpy(np.tile(Kr, (len(Rb), 1, 1))).float(), width, height,
                                  config=cfg)
        frames.append((img.clamp(0, 1).numpy() * 255 + 0.5).astype(np.uint8))
    return np.concatenate(frames)


def write_mp4(path: str | Path, frames: np.ndarray, fps: int = 12) -> None:
    """frames (F, H, W, 3) uint8, H and W even -> H.264 (libx264, yuv420p) MP4, one encoder thread
    (deterministic and within the stage's one-core budget). Written atomically."""
    import imageio_ffmpeg

    F, H, W, _ = frames.shape
    with atomic_path(path) as tmp:
        w = imageio_ffmpeg.write_frames(str(tmp), (W, H), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                        macro_block_size=2, quality=None, bitrate=None,
                                        output_params=["-threads", "1", "-crf", "20", "-f", "mp4"],
                                        ffmpeg_log_level="error")
        w.send(None)
        for f in frames:
            w.send(np.ascontiguousarray(f))
        w.close()


# ----------------------------------------------------------------------------- stage products

def path_for(cams: list, cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, int, int, np.ndarray]:
    """The novel views' path of a scene's cameras (reconbench.scene.Camera, >= 2): (tour order (V,), R (F, 3, 3),
    centres (F, 3), closed, W, H, OpenCV K (3, 3) at W x H); cfg: ReconstructConfig (novel_frames, novel_long_side).
    Both the fused-cloud and the splat-family views follow it."""
    C = np.stack([c.center for c in cams])
    order = tour_order(C)
    R, Cp, closed = camera_path(np.stack([cams[i].R for i in order]), C[order], cfg.novel_frames)
    ref = cams[order[0]]
    W, H, K = path_intrinsics(ref.width, ref.height, ref.K, cfg.novel_long_side)
    return order, R, Cp, closed, W, H, K


def splat_products(out, name: str, cams: list, points: np.ndarray, colors: np.ndarray, cloud_label: str,
                   units: str, cfg) -> dict[str, np.ndarray] | None:
    """`gaussians.ply`, `novel_views/NNN.png` and `novel_views.mp4` of one scene into `out`
    (reconstruct.run.Products), or the reason each is missing; prints the time it took.

    cams: the scene's cameras (reconbench.scene.Camera, the ones the fused cloud was made from);
    points (P, 3), colors (P, 3) in [0, 1]: the fused cloud `cloud_label` names; cfg: ReconstructConfig.
    Returns the Gaussians (`init_gaussians`), None when there are none.
    """
    from PIL import Image

    t0, c0 = time.perf_counter(), time.process_time()
    if len(points) < 2:
        out.miss("gaussians", f"{len(points)} fused point(s): no fused cloud to place Gaussians on")
        out.miss("novel views", "no Gaussians")
        return None
    g = init_gaussians(points, colors, cfg.splat_max_gaussians, cfg.splat_opacity, seed=0)
    write_splat_ply(out.path("gaussians.ply"), g)
    out.add("gaussians.ply", f"3D Gaussians initialised from {cloud_label} (one per point, at most "
            f"{cfg.splat_max_gaussians:,}; SH degree 0; isotropic, scale = mean distance to the 3 nearest "
            f"points; opacity {cfg.splat_opacity}; not fitted to the views)",
            "PLY binary little-endian, 3DGS layout: float32 " + " ".join(PLY_PROPERTIES) +
            " (opacity a logit, scales natural logs, rot (w, x, y, z))", units, gaussians=int(len(g["means"])))
    if len(cams) < 2:
        out.miss("novel views", f"{len(cams)} camera(s): a camera path needs at least 2")
        print(f"reconstruct {name}: gaussians {len(g['means'])} ({time.perf_counter() - t0:.1f} s)", flush=True)
        return g
    order, R, Cp, closed, W, H, K = path_for(cams, cfg)
    frames = render_path(g, R, Cp, K, W, H)
    for i, f in enumerate(frames):
        Image.fromarray(f).save(out.path(f"novel_views/{i:03d}.png"), optimize=False)
    E = np.tile(np.eye(4), (len(R), 1, 1))
    E[:, :3, :3] = R
    E[:, :3, 3] = -np.einsum("fij,fj->fi", R, Cp)
    write_json(out.path("novel_views/cameras.json"), {
        "convention": "OpenCV (x right, y down, z forward); E = world-to-camera 4x4; K at the frame size",
        "width": W, "height": H, "K": K.tolist(), "closed": bool(closed),
        "through_views": [int(cams[i].view) for i in order], "frames": [e.tolist() for e in E]})
    write_mp4(out.path("novel_views.mp4"), frames, cfg.novel_fps)
    path = (f"{'closed' if closed else 'open'} path through {len(cams)} cameras (spline of the centres, Slerp "
            f"of the rotations), rendered from gaussians.ply with reconbench.render (CPU)")
    out.add("novel_views/", f"{len(frames)} novel views as PNG NNN.png ({W}x{H}, 8-bit RGB, black background) "
            f"and cameras.json (K, world-to-camera E per frame); {path}", "PNG + JSON", "pixels", frames=len(frames))
    out.add("novel_views.mp4", f"the {len(frames)} novel views as a video, {cfg.novel_fps} fps", "MP4 H.264 "
            "(libx264, yuv420p)", "pixels", frames=len(frames), width=W, height=H)
    sec, cpu = time.perf_counter() - t0, time.process_time() - c0
    out.info["gaussians_novel_views_seconds"] = {"wall": round(sec, 2), "cpu": round(cpu, 2)}
    print(f"reconstruct {name}: gaussians {len(g['means'])}, {len(frames)} novel views {W}x{H} "
          f"({sec:.1f} s, {cpu:.1f} s CPU)", flush=True)
    return g
