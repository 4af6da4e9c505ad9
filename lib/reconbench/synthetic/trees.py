"""Procedural trees with and without leaves (seed 003, section 3.1), in place of Blender + The Grove.

A tree grows for 3-7 *flushes*. In each flush every living bud grows a shoot of a few internodes;
every internode node may carry lateral buds (spiral, opposite or whorled, per species) that grow in
the next flush. A bud's *vigor* sets its shoot length; the leader keeps `apical` of it, laterals get
`lateral` of it, so apical dominance shapes the tree. Shoots that leave the species' crown envelope
stop. Afterwards, lateral branches that start below `prune_height` of the tree height are removed,
radii follow the pipe model (r_parent^e = sum r_child^e), and the tree is scaled so its largest
extent (height or crown diameter) is `scale` and centred in the unit cube [-0.5, 0.5]^2 x [0, 1].

Per tree the module gives a skeleton graph (nodes with radius), a bark mesh of tapered cylinders and
leaves (diamond-shaped quads) on the outer twigs, i.e. on nodes that carry at most `leaf_tips`
branch tips, as in the seed's figures. Rendering uses open3d's RaycastingScene (no display).

Everything is drawn from `numpy.random.default_rng([seed, tree_index])`: the same params give the
same trees.

Ingest kind `synthetic_trees` writes one canonical scene per tree::

    <name>_NNNN/scene.json             kind synthetic_trees, species, generator params
               images/NNNN.png          leafy tree, 24 views (15 degree steps around z)
               depth/NNNN.npy           z-depth of the leafy tree (NaN = background)
               cameras.parquet          the ring of cameras (gt)
               geometry/skeleton.parquet, bark.ply, leafy.ply (bark faces first, then leaves)
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm.auto import tqdm

from reconbench.scene import Camera, SceneInfo, look_at, write_cameras, write_scene_info
from reconbench.scene import scene_dir as scene_folder

log = logging.getLogger("reconbench.synthetic.trees")

UP = np.array([0.0, 0.0, 1.0])
CUBE_CENTER = np.array([0.0, 0.0, 0.5])   # the tree's bounding cylinder is centred here
BACKGROUND_RGB = np.array([0.82, 0.87, 0.93])
BARK, LEAF = 0, 1                          # labels of ray hits


class TreeError(ValueError):
    """A generated tree or mesh is unusable (empty, NaN, outside the unit cube); the message says why."""


@dataclass(frozen=True)
class SpeciesPreset:
    """Growth and look of one species. Angles in degrees; lengths relative to the first shoot."""

    name: str
    branch_angle: float        # lateral angle to the parent shoot
    angle_jitter: float        # random spread of that angle
    phyllotaxis: str           # "spiral" (137.5 deg), "opposite" (decussate pairs) or "whorl" (at shoot tips)
    laterals: int              # lateral buds per node ("whorl": per shoot tip)
    internodes: int            # internodes per shoot
    apical: float              # vigor kept by the terminal bud (apical dominance)
    lateral: float             # vigor share of a lateral bud
    bud_break: float           # probability that a lateral bud grows
    tropism: float             # upward bend of laterals per internode (negative droops)
    tortuosity: float          # random bend per internode
    crown: str                 # "ellipsoid", "cone", "dome"
    crown_width: float         # crown diameter / height
    pipe_exponent: float       # pipe model exponent e
    leaf_length: float         # in unit-cube units (tree height ~ 0.6)
    leaf_width: float          # width / length
    leaves_per_node: float     # mean leaves per outer-twig node
    leaf_tips: int             # nodes carrying at most this many tips get leaves
    bark_rgb: tuple[float, float, float]
    leaf_rgb: tuple[float, float, float]


PRESETS: dict[str, SpeciesPreset] = {
    # olive: no strong leader, bushy, crooked, small narrow grey-green leaves, round crown
    "olive": SpeciesPreset("olive", 50, 15, "spiral", 1, 3, 0.62, 0.60, 0.85, 0.10, 0.35, "ellipsoid", 1.1,
                           2.2, 0.030, 0.32, 16.0, 12, (0.45, 0.42, 0.38), (0.42, 0.52, 0.36)),
    # maple: opposite buds, upright ovoid crown, broad leaves
    "maple": SpeciesPreset("maple", 40, 10, "opposite", 2, 3, 0.74, 0.50, 0.60, 0.20, 0.15, "ellipsoid", 0.8,
                           2.3, 0.042, 0.85, 12.0, 10, (0.40, 0.30, 0.22), (0.30, 0.55, 0.18)),
    # walnut: wide spreading dome, few thick limbs, large compound leaves
    "walnut": SpeciesPreset("walnut", 62, 12, "spiral", 1, 3, 0.66, 0.58, 0.75, 0.0, 0.20, "dome", 1.35,
                            2.0, 0.044, 0.50, 12.0, 10, (0.35, 0.30, 0.27), (0.28, 0.48, 0.20)),
    # pine: strong leader, whorls of near-horizontal branches, conical crown, needle tufts
    "pine": SpeciesPreset("pine", 78, 8, "whorl", 5, 3, 0.88, 0.42, 0.95, -0.05, 0.08, "cone", 0.7,
                          2.5, 0.036, 0.15, 24.0, 10, (0.42, 0.28, 0.20), (0.16, 0.36, 0.20)),
    # linden: straight trunk, dense dome-ovoid crown, heart-shaped (broad) leaves
    "linden": SpeciesPreset("linden", 45, 10, "spiral", 1, 3, 0.78, 0.52, 0.75, 0.25, 0.12, "ellipsoid", 0.75,
                            2.3, 0.040, 0.90, 14.0, 10, (0.38, 0.33, 0.28), (0.35, 0.58, 0.22)),
}


@dataclass
class Skeleton:
    """A tree as a graph of nodes. Node 0 is the trunk base; `parent[i] < i` for every other node.

    pos (N, 3) float64, parent (N,) int (-1 for the root), radius (N,) float64 (radius of the segment
    ending at the node), order (N,) int (0 trunk, 1 its laterals, ...).
    """

    pos: np.ndarray
    parent: np.ndarray
    radius: np.ndarray
    order: np.ndarray

    @property
    def n_segments(self) -> int:
        return int((self.parent >= 0).sum())

    def segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(a (S, 3), b (S, 3), r_a (S,), r_b (S,)): start, end and radii of every segment."""
        child = np.nonzero(self.parent >= 0)[0]
        par = self.parent[child]
        return self.pos[par], self.pos[child], self.radius[par], self.radius[child]

    def tips_below(self) -> np.ndarray:
        """(N,) int: number of branch tips in the subtree of each node."""
        n = len(self.pos)
        has_child = np.zeros(n, bool)
        has_child[self.parent[self.parent >= 0]] = True
        tips = (~has_child).astype(np.int64)
        for i in range(n - 1, 0, -1):
            tips[self.parent[i]] += tips[i]
        return tips

    def rotated_z(self, angle: float) -> "Skeleton":
        """The same skeleton rotated by `angle` radians about the vertical axis x = y = 0."""
        return Skeleton(self.pos @ rot_z(angle).T, self.parent, self.radius, self.order)


@dataclass
class Tree:
    """One generated tree: skeleton, bark mesh and leaf mesh (vertices (V, 3) float64, faces (F, 3) int32)."""

    name: str
    species: str
    flushes: int
    skeleton: Skeleton
    bark_vertices: np.ndarray
    bark_faces: np.ndarray
    leaf_vertices: np.ndarray
    leaf_faces: np.ndarray

    def leafy_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Bark and leaves in one mesh, bark faces first."""
        v = np.concatenate([self.bark_vertices, self.leaf_vertices])
        f = np.concatenate([self.bark_faces, self.leaf_faces + len(self.bark_vertices)])
        return v, f.astype(np.int32)


# ----------------------------------------------------------------------------- geometry helpers

def rot_z(angle: float) -> np.ndarray:
    """(3, 3) rotation by `angle` radians about +z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True).clip(1e-12)


def perpendicular_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (each (..., 3)) perpendicular to unit `d` (..., 3) and to each other."""
    helper = np.where(np.abs(d[..., 2:3]) < 0.9, UP, np.array([1.0, 0.0, 0.0]))
    e1 = _unit(np.cross(d, helper))
    return e1, np.cross(d, e1)


def check_mesh(vertices: np.ndarray, faces: np.ndarray, what: str) -> None:
    """Raise TreeError if the mesh has no faces, non-finite vertices or out-of-range face indices."""
    if len(faces) == 0:
        raise TreeError(f"{what}: mesh has no faces (an empty tree or no leaves); check the generator params")
    if not np.all(np.isfinite(vertices)):
        raise TreeError(f"{what}: {int((~np.isfinite(vertices)).any(1).sum())} vertices are NaN/inf")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise TreeError(f"{what}: face indices outside [0, {len(vertices)})")


# ----------------------------------------------------------------------------- growth

def _crown_limit(preset: SpeciesPreset, height: float, z_base: float):
    """Function (p (3,), leader) -> True while p is inside the species' crown envelope (raw growth units)."""
    radius = 0.5 * preset.crown_width * height
    z_top = 1.08 * height

    def inside(p: np.ndarray, leader: bool = False) -> bool:
        r = math.hypot(p[0], p[1])
        z = p[2]
        if z < 0 or z > z_top:
            return False
        if leader:  # the trunk leader only stops at the top
            return True
        if z < z_base:  # below the crown: only near the trunk
            return r < 0.15 * radius
        u = (z - z_base) / (z_top - z_base)  # 0 at the crown base, 1 at the top
        if preset.crown == "cone":
            limit = radius * (1.0 - u) + 0.05 * radius
        elif preset.crown == "dome":
            limit = radius * math.sqrt(max(0.0, 1.0 - u ** 2)) + 0.05 * radius
        else:  # ellipsoid
            limit = radius * math.sqrt(max(0.0, 1.0 - (2 * u - 1) ** 2)) + 0.05 * radius
        return r <= limit

    return inside


def grow_skeleton(preset: SpeciesPreset, flushes: int, rng: np.random.Generator, prune_height: float,
                  max_segments: int) -> Skeleton:
    """Grow a raw (unscaled) skeleton for `flushes` flushes; radii are set by `assign_radii` later."""
    pos, parent, order = [np.zeros(3)], [-1], [0]
    # expected leader height, used to place the crown envelope and the pruning zone during growth
    height = sum(math.sqrt(preset.apical ** f) for f in range(flushes))
    z_crown = prune_height * height
    inside = _crown_limit(preset, height, 0.8 * z_crown)
    buds = [(0, UP.copy(), 0, 1.0)]          # (node, direction, order, vigor)
    for _ in range(flushes):
        new_buds = []
        buds.sort(key=lambda b: -b[3])       # strongest first, so the segment cap cuts the weakest
        for node, d, o, vigor in buds:
            if len(pos) > max_segments:
                break
            # sqrt: weak shoots are shorter, but not so short that the crown collapses onto the trunk
            length = math.sqrt(vigor) / preset.internodes * (1.0 if o == 0 else 1.25)
            cur, phase = node, rng.uniform(0, 2 * math.pi)
            grown = True
            for k in range(preset.internodes):
                bend = rng.normal(0, preset.tortuosity * (0.4 if o == 0 else 1.0), 3)
                tropism = 0.5 if o == 0 else preset.tropism
                d = _unit(d + bend + tropism * UP)
                p = pos[cur] + d * length * rng.uniform(0.85, 1.15)
                if not inside(p, o == 0):
                    grown = False
                    break
                pos.append(p)
                parent.append(cur)
                order.append(o)
                cur = len(pos) - 1
                last = k == preset.internodes - 1
                if preset.phyllotaxis == "whorl":
                    azimuths = [phase + 2 * math.pi * j / preset.laterals for j in range(preset.laterals)] if last else []
                elif preset.phyllotaxis == "opposite":
                    azimuths = [phase + k * math.pi / 2, phase + k * math.pi / 2 + math.pi]
                else:
                    azimuths = [phase + k * math.radians(137.5) + j * 2 * math.pi / preset.laterals
                                for j in range(preset.laterals)]
                if o == 0 and p[2] < z_crown:
                    azimuths = []            # the clear trunk below the crown (pruned anyway)
                e1, e2 = perpendicular_basis(d)
                for az in azimuths:
                    if rng.random() > preset.bud_break:
                        continue
                    angle = math.radians(preset.branch_angle + rng.normal(0, preset.angle_jitter))
                    w = math.cos(az) * e1 + math.sin(az) * e2
                    new_buds.append((cur, _unit(math.cos(angle) * d + math.sin(angle) * w), o + 1,
                                     vigor * preset.lateral * rng.uniform(0.7, 1.0)))
            if grown and vigor * preset.apical > 0.06:
                new_buds.append((cur, d, o, vigor * preset.apical))
        buds = [b for b in new_buds if b[3] > 0.06]
    sk = Skeleton(np.array(pos), np.array(parent), np.zeros(len(pos)), np.array(order))
    return prune(sk, prune_height)


def prune(sk: Skeleton, prune_height: float) -> Skeleton:
    """Remove every lateral branch that starts below `prune_height` of the tree's height."""
    z0 = sk.pos[0, 2]
    limit = z0 + prune_height * (sk.pos[:, 2].max() - z0)
    keep = np.ones(len(sk.pos), bool)
    for i in range(1, len(sk.pos)):
        p = sk.parent[i]
        starts_lateral = sk.order[i] > sk.order[p]
        keep[i] = keep[p] and not (starts_lateral and sk.pos[p, 2] < limit)
    new_index = np.cumsum(keep) - 1
    par = sk.parent[keep]
    par = np.where(par >= 0, new_index[np.maximum(par, 0)], -1)
    return Skeleton(sk.pos[keep], par, sk.radius[keep], sk.order[keep])


def normalize(sk: Skeleton, scale: float) -> Skeleton:
    """Scale so that max(height, crown diameter) = `scale`, centred on CUBE_CENTER."""
    p = sk.pos - sk.pos[0]
    height = p[:, 2].max()
    crown_radius = np.hypot(p[:, 0], p[:, 1]).max()
    extent = max(height, 2 * crown_radius)
    if not np.isfinite(extent) or extent <= 0:
        raise TreeError("skeleton has no extent (a single node); check the generator params")
    s = scale / extent
    p = p * s + np.array([0.0, 0.0, CUBE_CENTER[2] - 0.5 * height * s])
    return Skeleton(p, sk.parent, sk.radius * s, sk.order)


def assign_radii(sk: Skeleton, preset: SpeciesPreset, tip_radius: float = 0.0022,
                 max_radius: float = 0.028) -> Skeleton:
    """Pipe-model radii (unit-cube units): tips get `tip_radius`, r_parent^e = sum of r_child^e."""
    e = preset.pipe_exponent
    acc = np.zeros(len(sk.pos))
    has_child = np.zeros(len(sk.pos), bool)
    has_child[sk.parent[sk.parent >= 0]] = True
    acc[~has_child] = tip_radius ** e
    for i in range(len(sk.pos) - 1, 0, -1):
        acc[sk.parent[i]] += acc[i]
    r = acc ** (1.0 / e)
    r = np.minimum(r, max_radius)
    return Skeleton(sk.pos, sk.parent, r, sk.order)


def check_inside_unit_cube(sk: Skeleton, what: str, margin: float = 0.0) -> None:
    """Raise TreeError if any skeleton node (plus its radius) leaves the unit cube [-0.5,0.5]^2 x [0,1]."""
    lo = sk.pos - sk.radius[:, None] - margin
    hi = sk.pos + sk.radius[:, None] + margin
    if lo[:, :2].min() < -0.5 or hi[:, :2].max() > 0.5 or lo[:, 2].min() < 0 or hi[:, 2].max() > 1:
        raise TreeError(f"{what}: the tree leaves the unit cube (bounds {lo.min(0).round(3)} .. "
                        f"{hi.max(0).round(3)}); lower trees.scale (now > 1 is impossible, <= 0.9 recommended)")


# ----------------------------------------------------------------------------- meshes

def bark_mesh(sk: Skeleton, sides: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Tapered open cylinders, one per segment -> vertices (2*S*sides, 3), faces (2*S*sides, 3)."""
    a, b, ra, rb = sk.segments()
    if len(a) == 0:
        raise TreeError("skeleton has no segments, so the bark mesh would have no faces")
    d = _unit(b - a)
    e1, e2 = perpendicular_basis(d)
    ang = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.cos(ang)[None, :, None] * e1[:, None] + np.sin(ang)[None, :, None] * e2[:, None]  # (S, n, 3)
    v0 = a[:, None] + ra[:, None, None] * ring
    v1 = b[:, None] + rb[:, None, None] * ring
    verts = np.concatenate([v0, v1], axis=1).reshape(-1, 3)           # per segment: ring a, then ring b
    k = np.arange(sides)
    kn = (k + 1) % sides
    local = np.concatenate([np.stack([k, kn, k + sides], 1), np.stack([k + sides, kn, kn + sides], 1)])
    faces = (np.arange(len(a))[:, None, None] * 2 * sides + local[None]).reshape(-1, 3)
    return verts, faces.astype(np.int32)


def leaf_mesh(sk: Skeleton, preset: SpeciesPreset, rng: np.random.Generator,
              density: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Diamond leaves on the outer twigs -> vertices (4L, 3), faces (2L, 3).

    A node gets Poisson(leaves_per_node * density) leaves if its subtree holds at most
    `leaf_tips` tips and it is not on the trunk. Each leaf points away from its node, tilted
    outward from the trunk axis, with a random roll.
    """
    tips = sk.tips_below()
    nodes = np.nonzero((tips <= preset.leaf_tips) & (sk.order > 0) & (sk.parent >= 0))[0]
    counts = rng.poisson(preset.leaves_per_node * density, len(nodes))
    at = np.repeat(nodes, counts)
    n = len(at)
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int32)
    seg_dir = _unit(sk.pos[at] - sk.pos[sk.parent[at]])
    outward = sk.pos[at] * np.array([1.0, 1.0, 0.0])
    outward = _unit(outward + 1e-6)
    axis = _unit(seg_dir + 0.8 * outward + rng.normal(0, 0.9, (n, 3)))
    length = preset.leaf_length * rng.uniform(0.75, 1.25, n)
    e1, e2 = perpendicular_basis(axis)
    roll = rng.uniform(0, 2 * np.pi, n)[:, None]
    side = np.cos(roll) * e1 + np.sin(roll) * e2
    base = sk.pos[at] + axis * (0.1 * length)[:, None]
    tip = base + axis * length[:, None]
    mid = base + axis * (0.45 * length)[:, None]
    half_w = (0.5 * preset.leaf_width * length)[:, None]
    verts = np.stack([base, mid + side * half_w, tip, mid - side * half_w], axis=1).reshape(-1, 3)
    local = np.array([[0, 1, 2], [0, 2, 3]])
    faces = (np.arange(n)[:, None, None] * 4 + local[None]).reshape(-1, 3)
    return verts, faces.astype(np.int32)


def make_tree(index: int, species: str, flushes: int, seed: int, prune_height: float = 0.4, scale: float = 0.6,
              bark_sides: int = 6, leaf_density: float = 1.0, max_segments: int = 2500, name: str = "") -> Tree:
    """Generate tree `index` deterministically from (seed, index)."""
    if species not in PRESETS:
        raise TreeError(f"unknown species {species!r}; valid species: {sorted(PRESETS)}")
    preset = PRESETS[species]
    rng = np.random.default_rng([seed, index])
    name = name or f"tree_{index:04d}"
    sk = grow_skeleton(preset, flushes, rng, prune_height, max_segments)
    if sk.n_segments < 2:
        raise TreeError(f"{name}: the {species} tree grew only {sk.n_segments} segment(s); "
                        f"raise flushes (now {flushes})")
    sk = assign_radii(normalize(sk, scale), preset)
    check_inside_unit_cube(sk, name)
    bv, bf = bark_mesh(sk, bark_sides)
    lv, lf = leaf_mesh(sk, preset, rng, leaf_density)
    check_mesh(bv, bf, f"{name} bark")
    if leaf_density > 0:
        check_mesh(lv, lf, f"{name} leaves")
    return Tree(name, species, flushes, sk, bv, bf, lv, lf)


def tree_plan(n_trees: int, species: list[str], flushes: tuple[int, int], seed: int) -> list[tuple[str, int]]:
    """(species, flushes) per tree: species cycled so all are equally represented, flushes uniform."""
    rng = np.random.default_rng([seed, 7919])
    lo, hi = flushes
    return [(species[i % len(species)], int(rng.integers(lo, hi + 1))) for i in range(n_trees)]


# ----------------------------------------------------------------------------- cameras and rendering

def ring_cameras(n_views: int, step_deg: float, distance: float, fov_deg: float, size: int) -> list[Camera]:
    """Cameras on a horizontal ring around the tree, looking at CUBE_CENTER.

    View 0 sits on the -y axis; view v is rotated by v * step_deg about +z. Square images of
    `size` pixels with a horizontal field of view `fov_deg` (pixel centres at integer coordinates).
    """
    f = 0.5 * size / math.tan(math.radians(fov_deg) / 2)
    cams = []
    for v in range(n_views):
        eye = CUBE_CENTER + rot_z(math.radians(v * step_deg)) @ np.array([0.0, -distance, 0.0])
        R, t = look_at(eye, CUBE_CENTER)
        cams.append(Camera(v, size, size, f, f, (size - 1) / 2, (size - 1) / 2, R, t, image=f"images/{v:04d}.png"))
    return cams


def view_angle(cam: Camera) -> float:
    """Azimuth (radians) of `cam` about +z relative to view 0 (on the -y axis)."""
    c = cam.center
    return math.atan2(c[1], c[0]) + math.pi / 2


def cube_half_tan(cam: Camera, extent: float) -> float:
    """Largest |x/z| or |y/z| (camera frame) of the 8 corners of the voxel cube of side `extent`
    centred on CUBE_CENTER: the half-size of the smallest centred image window that sees the cube."""
    h = extent / 2
    corners = CUBE_CENTER + h * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    pc = corners @ cam.R.T + cam.t
    if pc[:, 2].min() <= 0:
        raise TreeError(f"the voxel cube (side {extent}) reaches behind camera {cam.view}; raise render.distance")
    return float(np.abs(pc[:, :2] / pc[:, 2:3]).max())


def window_camera(cam: Camera, extent: float, size: int) -> Camera:
    """The crop of `cam` (same pose and optical axis) to the window that just sees the voxel cube,
    with `size` x `size` pixels. It is the seed's camera restricted to the pixels that matter, so
    the image resolution is spent on the tree and not on the background."""
    if abs(cam.cx - (cam.width - 1) / 2) > 0.5 or abs(cam.cy - (cam.height - 1) / 2) > 0.5:
        raise TreeError(f"camera {cam.view}: window_camera needs a centred principal point")
    f = 0.5 * size / cube_half_tan(cam, extent)
    return Camera(cam.view, size, size, f, f, (size - 1) / 2, (size - 1) / 2, cam.R, cam.t, cam.image, cam.dist,
                  cam.source)


def camera_rays(cam: Camera) -> np.ndarray:
    """(H, W, 6) float32 rays (origin, direction) with direction = R^T K^-1 [u, v, 1].

    The direction's camera-z component is 1, so a ray's hit distance t is the z-depth.
    """
    u, v = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    d_cam = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u, dtype=float)], -1)
    d_world = d_cam @ cam.R
    origin = np.broadcast_to(cam.center, d_world.shape)
    return np.concatenate([origin, d_world], -1).astype(np.float32)


class TreeRenderer:
    """Ray caster for one tree: bark (label 0) and leaves (label 1) as two open3d geometries."""

    def __init__(self, bark: tuple[np.ndarray, np.ndarray], leaves: tuple[np.ndarray, np.ndarray] | None):
        import open3d as o3d

        self._o3d = o3d
        self.scene = o3d.t.geometry.RaycastingScene()
        self.ids = {}
        for label, mesh in ((BARK, bark), (LEAF, leaves)):
            if mesh is None or len(mesh[1]) == 0:
                continue
            gid = self.scene.add_triangles(o3d.core.Tensor(np.asarray(mesh[0], np.float32)),
                                           o3d.core.Tensor(np.asarray(mesh[1], np.uint32)))
            self.ids[gid] = label

    def cast_rays(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arbitrary rays (R, 6) (origin, direction) -> hit distance t (R,) float64 (inf = nothing hit,
        in units of the direction's length) and label (R,) int8 (-1 nothing, 0 bark, 1 leaf)."""
        out = self.scene.cast_rays(self._o3d.core.Tensor(np.ascontiguousarray(rays, np.float32)))
        t = out["t_hit"].numpy().astype(np.float64)
        gid = out["geometry_ids"].numpy().astype(np.int64)
        label = np.full(t.shape, -1, np.int8)
        for g, lab in self.ids.items():
            label[np.isfinite(t) & (gid == g)] = lab
        return t, label

    def cast(self, cam: Camera) -> dict[str, np.ndarray]:
        """Render `cam`: depth (H, W) float32 z-depth (NaN = nothing hit), label (H, W) int8
        (-1 nothing, 0 bark, 1 leaf), normal (H, W, 3) float32 facing the camera."""
        rays = camera_rays(cam)
        out = self.scene.cast_rays(self._o3d.core.Tensor(rays))
        t = out["t_hit"].numpy()
        gid = out["geometry_ids"].numpy().astype(np.int64)
        hit = np.isfinite(t)
        label = np.full(t.shape, -1, np.int8)
        for g, lab in self.ids.items():
            label[hit & (gid == g)] = lab
        n = out["primitive_normals"].numpy()
        flip = np.sum(n * rays[..., 3:], -1, keepdims=True) > 0
        n = np.where(flip, -n, n)
        return {"depth": np.where(hit, t, np.nan).astype(np.float32), "label": label, "normal": n.astype(np.float32)}


def shade(render: dict[str, np.ndarray], bark_rgb, leaf_rgb, light: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 RGB in [0, 1]: Lambert shading (ambient 0.35) of bark/leaf albedo on a sky background."""
    light = _unit(np.asarray(light, float))
    lam = np.clip(render["normal"] @ light, 0, 1)[..., None]
    albedo = np.where(render["label"][..., None] == LEAF, np.asarray(leaf_rgb), np.asarray(bark_rgb))
    rgb = albedo * (0.35 + 0.65 * lam)
    return np.where(render["label"][..., None] >= 0, rgb, BACKGROUND_RGB).astype(np.float32)


# ----------------------------------------------------------------------------- laser-scan simulation

@dataclass
class ScanSimConfig:
    """Terrestrial laser scans of a synthetic tree, made to look like the real scans (params
    `volumetric.data.scan`). Every [lo, hi] range is drawn uniformly per sample, so densities, noise and
    coverage vary the way they do between real scans. Lengths in unit-cube units (tree ~ 0.6).

    Measured on the 6 AdTree scans, normalised like a synthetic tree, at the 32^3 grid (README
    "Sim to real"): 7k-29k points, 790-2170 occupied voxels (5-19 points per voxel; the synthetic bark
    target has 200-520), the azimuthal octants holding 1-6% to 21-41% of the points (a few scanner
    positions, not a ring).

    enabled:          build the scan-like inputs (`code_scan`, `target_scan`) beside the rendered ones
    positions:        [min, max] scanner positions per scan, each at an independent random azimuth
    distance:         [min, max] horizontal distance of a scanner from the trunk axis
    height:           [min, max] height of the scanner (the tree's base is at z ~ 0.2)
    angular_step_deg: angle between neighbouring laser rays (density falls with distance, as on a scanner)
    points:           [min, max] points kept per scan (random subsample of the hits)
    noise:            [min, max] standard deviation of the range noise along each ray
    leaf_keep:        [min, max] share of the rays that hit a leaf and return from it; the others pass the
                      foliage and return from the bark behind (0 = a leaf-off scan)
    hpr_factor:       open3d hidden-point-removal radius = hpr_factor * camera distance, used for the view of a
                      scan (synthetic here and real in evaluate); larger keeps more points
    """

    enabled: bool = False
    positions: list[int] = field(default_factory=lambda: [2, 4])
    distance: list[float] = field(default_factory=lambda: [1.2, 2.0])
    height: list[float] = field(default_factory=lambda: [0.05, 0.35])
    angular_step_deg: float = 0.1
    points: list[int] = field(default_factory=lambda: [7000, 29000])
    noise: list[float] = field(default_factory=lambda: [0.0, 0.002])
    leaf_keep: list[float] = field(default_factory=lambda: [0.0, 1.0])
    hpr_factor: float = 100.0

    def __post_init__(self) -> None:
        for key in ("positions", "distance", "height", "points", "noise", "leaf_keep"):
            v = getattr(self, key)
            if len(v) != 2 or not v[0] <= v[1]:
                raise ValueError(f"data.scan.{key} must be [min, max] with min <= max, got {v}")
        if self.positions[0] < 1 or self.points[0] < 100 or self.noise[0] < 0:
            raise ValueError("data.scan: positions >= 1, points >= 100 and noise >= 0 are required")
        if not (0 <= self.leaf_keep[0] and self.leaf_keep[1] <= 1):
            raise ValueError(f"data.scan.leaf_keep must lie in [0, 1], got {self.leaf_keep}")
        if self.distance[0] <= 0.6 or not 0.01 <= self.angular_step_deg <= 2 or self.hpr_factor <= 0:
            raise ValueError("data.scan: distance must be > 0.6 (outside the tree), angular_step_deg in "
                             "[0.01, 2] and hpr_factor > 0")


def scanner_rays(eye: np.ndarray, box_lo: np.ndarray, box_hi: np.ndarray, step: float) -> np.ndarray:
    """(R, 6) float32 rays (origin, unit direction) from `eye` (3,) on a regular azimuth/elevation grid
    of `step` radians that covers the box [box_lo, box_hi] (3,) as seen from `eye`."""
    corners = np.array([[x, y, z] for x in (box_lo[0], box_hi[0]) for y in (box_lo[1], box_hi[1])
                        for z in (box_lo[2], box_hi[2])]) - eye
    az0 = math.atan2(-eye[1], -eye[0])                        # towards the trunk axis
    az = (np.arctan2(corners[:, 1], corners[:, 0]) - az0 + math.pi) % (2 * math.pi) - math.pi
    el = np.arctan2(corners[:, 2], np.hypot(corners[:, 0], corners[:, 1]))
    a = az0 + np.arange(az.min(), az.max() + step, step)
    e = np.arange(el.min(), el.max() + step, step)
    A, E = np.meshgrid(a, e, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    return np.concatenate([np.broadcast_to(eye, d.shape), d], 1).astype(np.float32)


def scan_points(leafy: TreeRenderer, leafless: TreeRenderer, eyes: np.ndarray, box_lo: np.ndarray,
                box_hi: np.ndarray, step: float, leaf_keep: float, sigma: float, n_keep: int,
                rng: np.random.Generator) -> np.ndarray:
    """Laser returns of scanners at `eyes` (K, 3) on rays `step` radians apart at the box [box_lo, box_hi]
    -> (M, 3) float64, M <= n_keep. A beam that hits a leaf returns from it with probability `leaf_keep`,
    otherwise from the bark behind (the leafless tree); Gaussian range noise `sigma` along the beam."""
    pts = []
    for eye in np.asarray(eyes, float):
        rays = scanner_rays(eye, box_lo, box_hi, step)
        t_leafy, lab = leafy.cast_rays(rays)
        t_bare, _ = leafless.cast_rays(rays)
        through = (lab == LEAF) & (rng.random(len(rays)) >= leaf_keep)
        t = np.where(through, t_bare, t_leafy)
        hit = np.isfinite(t)
        t = t[hit] + (rng.normal(0, sigma, int(hit.sum())) if sigma > 0 else 0.0)
        pts.append(rays[hit, :3].astype(np.float64) + t[:, None] * rays[hit, 3:])
    p = np.concatenate(pts) if pts else np.zeros((0, 3))
    if len(p) > n_keep:
        p = p[np.sort(rng.choice(len(p), n_keep, replace=False))]
    return p


def simulate_scan(leafy: TreeRenderer, leafless: TreeRenderer, box_lo: np.ndarray, box_hi: np.ndarray,
                  cfg: ScanSimConfig, rng: np.random.Generator) -> np.ndarray:
    """One simulated terrestrial laser scan of a tree -> (M, 3) float64 points, M <= cfg.points[1].

    Draws from `cfg`'s ranges the number of scanners (each at a random azimuth, distance and height), the
    share of beams returning from leaves, the range noise and the point count, then `scan_points`.
    """
    n_pos = int(rng.integers(cfg.positions[0], cfg.positions[1] + 1))
    leaf_keep, sigma = rng.uniform(*cfg.leaf_keep), rng.uniform(*cfg.noise)
    n_keep = int(rng.integers(cfg.points[0], cfg.points[1] + 1))
    a = rng.uniform(0, 2 * math.pi, n_pos)
    dist, h = rng.uniform(*cfg.distance, n_pos), rng.uniform(*cfg.height, n_pos)
    eyes = np.stack([dist * np.cos(a), dist * np.sin(a), h], 1)
    p = scan_points(leafy, leafless, eyes, box_lo, box_hi, math.radians(cfg.angular_step_deg), leaf_keep, sigma,
                    n_keep, rng)
    if len(p) < 100:
        raise TreeError(f"simulated scan has only {len(p)} points; lower data.scan.distance or angular_step_deg")
    return p


# ----------------------------------------------------------------------------- files

def write_tree_geometry(geometry_dir: Path, tree: Tree) -> None:
    """skeleton.parquet, bark.ply and leafy.ply (bark faces first) under `geometry_dir`."""
    import trimesh

    geometry_dir.mkdir(parents=True, exist_ok=True)
    sk = tree.skeleton
    pq.write_table(pa.table({"node": np.arange(len(sk.pos), dtype=np.int32), "parent": sk.parent.astype(np.int32),
                             "x": sk.pos[:, 0], "y": sk.pos[:, 1], "z": sk.pos[:, 2], "radius": sk.radius,
                             "order": sk.order.astype(np.int32)}), geometry_dir / "skeleton.parquet")
    preset = PRESETS[tree.species]
    bark_c = np.tile((np.array(preset.bark_rgb) * 255).astype(np.uint8), (len(tree.bark_vertices), 1))
    trimesh.Trimesh(tree.bark_vertices, tree.bark_faces, vertex_colors=bark_c, process=False).export(
        geometry_dir / "bark.ply")
    v, f = tree.leafy_mesh()
    leaf_c = np.tile((np.array(preset.leaf_rgb) * 255).astype(np.uint8), (len(tree.leaf_vertices), 1))
    trimesh.Trimesh(v, f, vertex_colors=np.concatenate([bark_c, leaf_c]), process=False).export(
        geometry_dir / "leafy.ply")


def read_tree_geometry(scene_dir: Path) -> Tree:
    """Load the tree of a `synthetic_trees` scene (inverse of `write_tree_geometry`)."""
    import trimesh

    from reconbench.scene import read_scene_info

    info = read_scene_info(scene_dir)
    g = Path(scene_dir) / "geometry"
    if not (g / "skeleton.parquet").is_file() or not (g / "leafy.ply").is_file():
        raise TreeError(f"{g}: skeleton.parquet or leafy.ply missing; re-run ingest for this scene")
    t = pq.read_table(g / "skeleton.parquet").to_pydict()
    sk = Skeleton(np.stack([t["x"], t["y"], t["z"]], 1), np.asarray(t["parent"]), np.asarray(t["radius"]),
                  np.asarray(t["order"]))
    mesh = trimesh.load(g / "leafy.ply", process=False, force="mesh")
    v, f = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32)
    nbv, nbf = info.extra["bark_vertices"], info.extra["bark_faces"]
    bark_f, leaf_f = f[:nbf], f[nbf:] - nbv
    check_mesh(v, f, str(g / "leafy.ply"))
    return Tree(info.name, info.extra["species"], info.extra["flushes"], sk, v[:nbv], bark_f, v[nbv:], leaf_f)


# ----------------------------------------------------------------------------- generator and camera-ring configs

SPECIES = ("olive", "maple", "walnut", "pine", "linden")


@dataclass
class TreeGenConfig:
    """Procedural trees (reconbench.synthetic.trees), in place of the seed's Blender/Grove plugin.

    n_trees:       trees generated (split by tree into train/val/test by the dataset stage)
    species:       presets used, cycled over trees so every species is equally represented
    flushes:       [min, max] growth flushes per tree (seed: 3-7), drawn uniformly per tree
    prune_height:  lateral branches starting below this share of the tree height are removed (seed: 0.4)
    scale:         the tree's largest extent (height or crown diameter) in the unit cube (seed: 0.6)
    bark_sides:    sides of each tapered-cylinder segment of the bark mesh
    leaf_density:  multiplier on the species' leaves per outer-twig node (1 = the preset's foliage)
    max_segments:  cap on skeleton segments per tree (keeps meshes and voxelisation bounded)
    seed_offset:   added to the global seed, so a second tree set can be drawn without changing `seed`
    """

    n_trees: int = 150
    species: list[str] = field(default_factory=lambda: list(SPECIES))
    flushes: list[int] = field(default_factory=lambda: [3, 7])
    prune_height: float = 0.4
    scale: float = 0.6
    bark_sides: int = 6
    leaf_density: float = 1.0
    max_segments: int = 2500
    seed_offset: int = 0

    def __post_init__(self) -> None:
        bad = sorted(set(self.species) - set(SPECIES))
        if bad or not self.species:
            raise ValueError(f"species {bad or self.species} unknown/empty; valid species: {list(SPECIES)}")
        if len(self.flushes) != 2 or not 1 <= self.flushes[0] <= self.flushes[1]:
            raise ValueError(f"flushes must be [min, max] with 1 <= min <= max, got {self.flushes}")
        if not 0 < self.scale <= 1:
            raise ValueError(f"scale must be in (0, 1] so the tree fits the unit cube, got {self.scale}")
        if not 0 <= self.prune_height < 1:
            raise ValueError(f"prune_height must be in [0, 1), got {self.prune_height}")
        if self.n_trees < 1 or self.bark_sides < 3:
            raise ValueError(f"n_trees must be >= 1 and bark_sides >= 3 (got {self.n_trees}, {self.bark_sides})")


@dataclass
class RenderConfig:
    """Camera ring around the tree (seed: 24 views, 15 degrees apart, 1.5 m, 90 degree FOV).

    image_size: square render size in pixels for the scene images written by ingest and for the
                depth image the D3D input is carved from (high enough that every voxel is hit by
                several rays; the D2D network input is resized to `data.image_size`)
    light:      direction the light comes from (world, z up) for the Lambert shading of the RGB images
    """

    n_views: int = 24
    view_step_deg: float = 15.0
    distance: float = 1.5
    fov_deg: float = 90.0
    image_size: int = 128
    light: list[float] = field(default_factory=lambda: [0.4, -0.6, 0.7])

    def __post_init__(self) -> None:
        if self.n_views < 1 or self.image_size < 8:
            raise ValueError(f"n_views must be >= 1 and image_size >= 8 (got {self.n_views}, {self.image_size})")
        if not 10 <= self.fov_deg < 170 or self.distance <= 0.9:
            raise ValueError(f"fov_deg must be in [10, 170) and distance > 0.9 (outside the unit cube), "
                             f"got {self.fov_deg}, {self.distance}")



# ----------------------------------------------------------------------------- ingest

def ingest(src, scenes_root: Path, ctx) -> list[str]:
    """Ingest kind `synthetic_trees`: one canonical scene per tree (see the module docstring)."""
    from reconbench.config import from_dict

    opts = src.options or {}
    unknown = sorted(set(opts) - {"trees", "render"})
    if unknown:
        from reconbench.config import ConfigError

        raise ConfigError(f"ingest source {src.name!r} (synthetic_trees) options: unknown key(s) {unknown}; "
                          f"valid keys: ['render', 'trees']")
    tcfg = from_dict(TreeGenConfig, opts.get("trees", {}), f"ingest source {src.name!r} options.trees")
    rcfg = from_dict(RenderConfig, opts.get("render", {}), f"ingest source {src.name!r} options.render")
    size = min(rcfg.image_size, int(getattr(ctx, "max_image_size", rcfg.image_size)))
    seed = int(getattr(ctx, "seed", 0)) + tcfg.seed_offset
    compress = int(getattr(ctx, "png_compress_level", 3))
    cams = ring_cameras(rcfg.n_views, rcfg.view_step_deg, rcfg.distance, rcfg.fov_deg, size)
    names = []
    plan = tree_plan(tcfg.n_trees, tcfg.species, tuple(tcfg.flushes), seed)
    for i, (species, flushes) in enumerate(tqdm(plan, desc=f"ingest {src.name} trees", mininterval=2.0)):
        name = f"{src.name}_{i:04d}"
        tree = make_tree(i, species, flushes, seed, tcfg.prune_height, tcfg.scale, tcfg.bark_sides,
                         tcfg.leaf_density, tcfg.max_segments, name)
        scene_dir = scene_folder(scenes_root, name)  # validated, inside scenes_root
        if scene_dir.exists():
            raise TreeError(f"duplicate scene name {name!r}: two sources produce it; rename one source")
        write_scene(scene_dir, tree, cams, tcfg, rcfg, seed, compress)
        names.append(name)
    return names


def write_scene(scene_dir: Path, tree: Tree, cams: list[Camera], tcfg, rcfg, seed: int, compress: int = 3) -> None:
    """Render the leafy tree from every camera and write the canonical scene folder."""
    from PIL import Image

    scene_dir.mkdir(parents=True)
    preset = PRESETS[tree.species]
    renderer = TreeRenderer((tree.bark_vertices, tree.bark_faces), (tree.leaf_vertices, tree.leaf_faces))
    (scene_dir / "images").mkdir()
    (scene_dir / "depth").mkdir()
    for cam in cams:
        r = renderer.cast(cam)
        if not np.isfinite(r["depth"]).any():
            raise TreeError(f"{scene_dir.name} view {cam.view}: the camera sees nothing (empty depth image); "
                            f"check render.distance / fov_deg")
        rgb = (shade(r, preset.bark_rgb, preset.leaf_rgb, rcfg.light) * 255 + 0.5).astype(np.uint8)
        Image.fromarray(rgb, "RGB").save(scene_dir / "images" / f"{cam.view:04d}.png", compress_level=compress)
        np.save(scene_dir / "depth" / f"{cam.view:04d}.npy", r["depth"])
    write_cameras(scene_dir / "cameras.parquet", cams)
    write_tree_geometry(scene_dir / "geometry", tree)
    write_scene_info(scene_dir, SceneInfo(
        name=scene_dir.name, kind="synthetic_trees", provenance="reconbench.synthetic.trees (procedural)",
        license="generated; no third-party content", has_gt_cameras=True,
        extra={"run_sfm": False, "species": tree.species, "flushes": tree.flushes, "seed": seed,
               "bark_vertices": int(len(tree.bark_vertices)), "bark_faces": int(len(tree.bark_faces)),
               "n_nodes": int(len(tree.skeleton.pos)), "n_leaves": int(len(tree.leaf_faces) // 2),
               "trees": asdict(tcfg), "render": asdict(rcfg)}))
