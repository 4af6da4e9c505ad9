"""Rasterizer: known answers, and agreement with gsplat's own PyTorch reference (outputs, gradients).

gsplat 1.5.3's `accumulate` composites through nerfacc's packed scans, which are CUDA-only; the
test runs gsplat's `accumulate` unchanged with a small CPU stand-in for those two nerfacc
functions (a dense exclusive cumprod per ray, and a scatter-add).
"""

from __future__ import annotations

import math
import sys
import types
from dataclasses import replace

import gsplat.cuda._torch_impl as T   # gsplat is pinned (requirements.lock): a broken reference must fail, not skip
import pytest
import torch

from reconbench.render import (RasterConfig, composite_tiles, covariance_3d, isect_tiles, project_gaussians,
                               rasterize, sh_to_rgb, tile_grid)


ALL = RasterConfig(alpha_min=0.0, transmittance_min=0.0, backend="torch")  # composite every intersection
METHODS = ["pairs", "tiles"]  # the fast path (the default) and the dense per-tile reference


def _camera(f=60.0, w=48, h=40, cx=None, cy=None):
    K = torch.tensor([[f, 0, w / 2 if cx is None else cx], [0, f, h / 2 if cy is None else cy], [0, 0, 1.0]])
    return K


def _look_at(eye, target=(0.0, 0.0, 0.0)) -> torch.Tensor:
    """World-to-camera 4x4 (OpenCV axes) for a camera at `eye` looking at `target`, y down."""
    eye, target = torch.tensor(eye), torch.tensor(target)
    z = torch.nn.functional.normalize(target - eye, dim=0)
    x = torch.nn.functional.normalize(torch.linalg.cross(z, torch.tensor([0.0, -1.0, 0.0])), dim=0)
    y = torch.linalg.cross(z, x)
    R = torch.stack([x, y, z])
    M = torch.eye(4)
    M[:3, :3], M[:3, 3] = R, -R @ eye
    return M


def _scene(n=40, seed=0, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    means = (torch.rand(n, 3, generator=g) - 0.5) * 1.2
    quats = torch.randn(n, 4, generator=g)
    scales = torch.rand(n, 3, generator=g) * 0.12 + 0.03
    opac = torch.rand(n, generator=g) * 0.8 + 0.1
    feats = torch.rand(n, 5, generator=g)
    viewmats = torch.stack([_look_at((0.3, -0.4, -3.0)), _look_at((-1.5, -0.5, -2.5))])
    Ks = torch.stack([_camera(), _camera(f=50.0, cx=22.0, cy=21.0)])
    out = [means, quats, scales, opac, feats, viewmats, Ks]
    return [x.to(dtype) for x in out]


# ---------------------------------------------------------------------------------- known answers


def test_one_gaussian_peak_and_footprint():
    """Isotropic Gaussian (scale s, depth z) on the axis: sigma_px^2 = (f s / z)^2 + eps2d."""
    f, s, z, o = 40.0, 0.1, 2.0, 0.8
    W = H = 33
    K = torch.tensor([[f, 0, 16.5], [0, f, 16.5], [0, 0, 1.0]])[None]  # mean lands on pixel (16, 16)'s centre
    colour = torch.tensor([[0.2, 0.6, 1.0]])
    r, a, d = rasterize(torch.tensor([[0.0, 0.0, z]]), torch.tensor([[1.0, 0, 0, 0]]), torch.full((1, 3), s),
                        torch.tensor([o]), colour, torch.eye(4)[None], K, W, H)
    var = (f * s / z) ** 2 + 0.3
    assert torch.allclose(a[0, 16, 16, 0], torch.tensor(o), atol=1e-6)
    assert torch.allclose(r[0, 16, 16], o * colour[0], atol=1e-6)
    assert torch.allclose(d[0, 16, 16, 0], torch.tensor(z), atol=1e-5)
    for k in (1, 2, 3):  # profile along a row
        assert math.isclose(float(a[0, 16, 16 + k, 0]), o * math.exp(-0.5 * k * k / var), rel_tol=1e-5)
    # footprint: pixels with o exp(-r^2 / (2 var)) >= 1/255, counted from the formula
    r2_max = 2 * var * math.log(255 * o)
    expected = sum(1 for dx in range(-16, 17) for dy in range(-16, 17) if dx * dx + dy * dy <= r2_max)
    assert int((a[0, ..., 0] > 0).sum()) == expected
    assert torch.all(d[0][a[0] > 0] - z < 1e-5)


def test_jacobian_clamp_near_the_image_edge():
    """The EWA Jacobian is taken at the mean clamped to the frustum plus 0.3 x tan(fov / 2) on each side
    (3DGS's 1.3x field of view). f = 100, a 100 x 100 image, principal point (50, 50): tan(fov/2) = 0.5, so
    x/z is clamped to [-0.65, 0.65]. An isotropic Gaussian (variance s^2, depth z) at x/z = a has
    Sigma'_xx = (f s / z)^2 (1 + a'^2) + eps2d, a' = clamp(a) (J's row 0 is f/z (1, 0, -a')), and
    Sigma'_yy = (f s / z)^2 + eps2d on the row y = 0 (no tilt in y)."""
    f, s, z, eps = 100.0, 0.05, 2.0, 0.3
    K = torch.tensor([[f, 0, 50.0], [0, f, 50.0], [0, 0, 1.0]])[None]
    ratios = [0.0, 0.4, 0.6, 0.7, 1.0, -1.0]        # inside the image; inside the margin; past it (u = 120, 150, -50)
    means = torch.tensor([[a * z, 0.0, z] for a in ratios])
    covars = torch.eye(3).expand(len(ratios), 3, 3) * s * s
    p = project_gaussians(means, covars, torch.eye(4)[None], K, 100, 100, eps2d=eps)
    base = (f * s / z) ** 2
    for i, a in enumerate(ratios):
        a_clamped = max(-0.65, min(0.65, a))
        assert math.isclose(float(p.cov2d[0, i, 0, 0]), base * (1 + a_clamped ** 2) + eps, rel_tol=1e-5), (a, p.cov2d[0, i])
        assert math.isclose(float(p.cov2d[0, i, 1, 1]), base + eps, rel_tol=1e-5)
        assert math.isclose(float(p.means2d[0, i, 0]), 50 + f * a, rel_tol=1e-6)     # the mean itself is not clamped
    # the Gaussian just past the right edge (u = 120, radius 3.33 sigma < 20 px) is culled; at u = 60 it is not
    assert int(p.radii[0, 3].max()) == 0 and int(p.radii[0, 1].min()) > 0


def _two(front_colour, back_colour, order):
    f, W, H = 40.0, 17, 17
    K = torch.tensor([[f, 0, 8.5], [0, f, 8.5], [0, 0, 1.0]])[None]
    means = torch.tensor([[0.0, 0.0, 2.0], [0.0, 0.0, 4.0]])  # same footprint: scale grows with depth
    scales = torch.tensor([[0.1] * 3, [0.2] * 3])
    cols = torch.stack([front_colour, back_colour])
    idx = torch.tensor(order)
    return rasterize(means[idx], torch.tensor([[1.0, 0, 0, 0]] * 2), scales[idx], torch.tensor([0.5, 0.5]),
                     cols[idx], torch.eye(4)[None], K, W, H)


def test_two_overlapping_compositing_order():
    red, blue = torch.tensor([1.0, 0, 0]), torch.tensor([0, 0, 1.0])
    for order in ([0, 1], [1, 0]):  # input order must not matter, depth order does
        r, a, d = _two(red, blue, order)
        assert torch.allclose(r[0, 8, 8], torch.tensor([0.5, 0.0, 0.25]), atol=1e-6)
        assert torch.allclose(a[0, 8, 8, 0], torch.tensor(0.75), atol=1e-6)
        assert torch.allclose(d[0, 8, 8, 0], torch.tensor((0.5 * 2 + 0.25 * 4) / 0.75), atol=1e-5)
    r, _, _ = _two(blue, red, [0, 1])
    assert torch.allclose(r[0, 8, 8], torch.tensor([0.25, 0.0, 0.5]), atol=1e-6)


def test_background_and_behind_camera():
    K = _camera()[None]
    r, a, d = rasterize(torch.tensor([[0.0, 0.0, -2.0]]), torch.tensor([[1.0, 0, 0, 0]]), torch.full((1, 3), 0.3),
                        torch.tensor([0.9]), torch.ones(1, 3), torch.eye(4)[None], K, 48, 40,
                        backgrounds=torch.tensor([[0.1, 0.2, 0.3]]))
    assert float(a.max()) == 0.0 and float(d.abs().max()) == 0.0
    assert torch.allclose(r, torch.tensor([0.1, 0.2, 0.3]).expand_as(r))


def test_bad_input_named_errors():
    args = _scene(n=4)
    means = args[0].clone()
    means[1, 2] = float("nan")
    with pytest.raises(ValueError, match="means has 1 NaN"):
        rasterize(means, *args[1:], 48, 40)
    with pytest.raises(ValueError, match="zero area"):
        rasterize(*args, 0, 40)
    with pytest.raises(ValueError, match="quats has shape"):
        rasterize(args[0], args[1][:3], *args[2:], 48, 40)


# ------------------------------------------------------------------------------ gsplat reference


def _grads(out, inputs, seed=1):
    g = torch.Generator().manual_seed(seed)
    loss = sum((o * torch.randn(o.shape, generator=g, dtype=o.dtype)).sum() for o in out)
    return torch.autograd.grad(loss, inputs, allow_unused=True)


def _close(a, b, tol=1e-4):
    assert a.shape == b.shape
    assert torch.allclose(a, b, atol=tol, rtol=tol), float((a - b).abs().max())


def test_covariance_matches_gsplat():
    _, quats, scales, *_ = _scene()
    q1, s1 = quats.clone().requires_grad_(), scales.clone().requires_grad_()
    q2, s2 = quats.clone().requires_grad_(), scales.clone().requires_grad_()
    mine = covariance_3d(q1, s1)
    ref, _ = T._quat_scale_to_covar_preci(q2, s2, compute_preci=False)
    _close(mine, ref)
    for a, b in zip(_grads([mine], [q1, s1]), _grads([ref], [q2, s2])):
        _close(a, b)


def test_projection_matches_gsplat():
    means, quats, scales, _, _, viewmats, Ks = _scene()
    covars = covariance_3d(quats, scales).detach()
    ins1 = [x.clone().requires_grad_() for x in (means, covars, viewmats)]
    ins2 = [x.clone().requires_grad_() for x in (means, covars, viewmats)]
    p = project_gaussians(*ins1[:2], ins1[2], Ks, 48, 40)
    radii, m2d, depths, conics, _ = T._fully_fused_projection(*ins2[:2], ins2[2], Ks, 48, 40)
    assert torch.equal(p.radii, radii) and int((radii > 0).all(-1).sum()) > 40  # most are visible
    for a, b in zip((p.means2d, p.depths, p.conics), (m2d, depths, conics)):
        _close(a, b)
    for a, b in zip(_grads([p.means2d, p.depths, p.conics], ins1), _grads([m2d, depths, conics], ins2)):
        _close(a, b, 1e-3 * float(b.abs().max()))  # relative to the gradient's scale (pixels / m^2)


@pytest.mark.parametrize("degree", [0, 1])
def test_sh_matches_gsplat(degree):
    g = torch.Generator().manual_seed(3)
    coeffs = torch.randn(20, (degree + 1) ** 2, 3, generator=g)
    dirs = torch.randn(20, 3, generator=g)
    c1, d1 = coeffs.clone().requires_grad_(), dirs.clone().requires_grad_()
    c2, d2 = coeffs.clone().requires_grad_(), dirs.clone().requires_grad_()
    mine = sh_to_rgb(c1, d1)
    ref = torch.clamp_min(T._spherical_harmonics(degree, d2, c2) + 0.5, 0.0)  # gsplat.rasterization's rule
    _close(mine, ref)
    for a, b in zip(_grads([mine], [c1, d1]), _grads([ref], [c2, d2])):
        if degree == 0 and b is None:
            assert a is None or float(a.abs().max()) == 0.0
        else:
            _close(a, b)


def test_tile_intersections_match_gsplat():
    means, quats, scales, _, _, viewmats, Ks = _scene(n=30)
    p = project_gaussians(means, covariance_3d(quats, scales), viewmats, Ks, 48, 40)
    tw, th = tile_grid(48, 40, 16)
    mine = isect_tiles(p.means2d, p.radii, p.depths, 16, tw, th)
    tpg, ids, flat = T._isect_tiles(p.means2d, p.radii, p.depths, 16, tw, th)
    assert torch.equal(mine.tiles_per_gauss, tpg)
    assert torch.equal(mine.isect_ids, ids)  # same 64-bit keys, same order
    assert torch.equal(mine.flatten_ids, flat.long())
    assert ids.numel() > 60


class _CpuNerfacc(types.ModuleType):
    """CPU stand-in for the two packed nerfacc scans gsplat's `accumulate` calls (samples sorted by ray)."""

    def __init__(self):
        super().__init__("nerfacc")

    @staticmethod
    def _rank(ray_indices):
        first = torch.searchsorted(ray_indices, ray_indices, right=False)
        return torch.arange(ray_indices.numel()) - first

    def render_weight_from_alpha(self, alphas, ray_indices, n_rays):
        rank = self._rank(ray_indices)
        dense = torch.ones(n_rays, int(rank.max()) + 1, dtype=alphas.dtype)
        dense = dense.index_put((ray_indices, rank), 1.0 - alphas)
        trans_excl = torch.cat([torch.ones_like(dense[:, :1]), torch.cumprod(dense, 1)[:, :-1]], 1)
        trans = trans_excl[ray_indices, rank]
        return alphas * trans, trans

    def accumulate_along_rays(self, weights, values, ray_indices, n_rays):
        src = weights[:, None] if values is None else weights[:, None] * values
        return torch.zeros(n_rays, src.shape[1], dtype=src.dtype).index_add(0, ray_indices, src)


def _reference_render(means, quats, scales, opac, feats, viewmats, Ks, W, H, monkeypatch):
    """gsplat's reference functions end to end: covariance, projection, tiles, pairs, `accumulate`."""
    monkeypatch.setitem(sys.modules, "nerfacc", _CpuNerfacc())
    C, N = viewmats.shape[0], means.shape[0]
    covars, _ = T._quat_scale_to_covar_preci(quats, scales, compute_preci=False)
    radii, m2d, depths, conics, _ = T._fully_fused_projection(means, covars, viewmats, Ks, W, H)
    tw, th = tile_grid(W, H, 16)
    _, ids, flat = T._isect_tiles(m2d, radii, depths, 16, tw, th)
    # every pixel of a tile pairs with every Gaussian binned to that tile, in depth order
    tile_bits = (tw * th).bit_length()
    img = (ids >> 32) >> tile_bits
    tile = (ids >> 32) & ((1 << tile_bits) - 1)
    p = torch.arange(256)
    px = (tile % tw)[:, None] * 16 + p % 16
    py = (tile // tw)[:, None] * 16 + p // 16
    inside = (px < W) & (py < H)
    gid = (flat.long() % N)[:, None].expand_as(px)[inside]
    img_ids = img[:, None].expand_as(px)[inside]
    pix = (py * W + px)[inside]
    dep = depths.detach()[img_ids, gid]
    order = torch.argsort(dep, stable=True)
    order = order[torch.argsort((img_ids * H * W + pix)[order], stable=True)]
    feats_d = torch.cat([feats[None].expand(C, -1, -1), depths[..., None]], -1)
    r, a = T.accumulate(m2d, conics, opac[None].expand(C, -1), feats_d, gid[order], pix[order], img_ids[order], W, H)
    return r[..., :-1], a, r[..., -1:] / a.clamp(min=1e-10)


@pytest.mark.parametrize("method", METHODS)
def test_full_render_and_gradients_match_gsplat_reference(monkeypatch, method):
    args = _scene(n=40)
    W, H = 48, 40
    ins1 = [x.clone().requires_grad_() for x in args]
    ins2 = [x.clone().requires_grad_() for x in args]
    out1 = rasterize(*ins1, W, H, config=replace(ALL, method=method))
    out2 = _reference_render(*ins2, W, H, monkeypatch)
    assert float(out1[1][0].detach().max()) > 0.5 and float(out1[1][1].detach().max()) > 0.5  # both cameras see it
    for a, b in zip(out1, out2):
        _close(a, b)
    g1, g2 = _grads(out1, ins1[:6]), _grads(out2, ins2[:6])  # means, quats, scales, opacities, features, viewmats
    for name, a, b in zip(["means", "quats", "scales", "opacities", "features", "viewmats"], g1, g2):
        assert float(b.abs().max()) > 0, name
        _close(a, b, 1e-4 * max(1.0, float(b.abs().max())))


def _kernel_reference(means, quats, scales, opac, feats, viewmats, Ks, W, H):
    """gsplat's CUDA compositing loop, written sequentially over depth-sorted Gaussians (dense, no tiles)."""
    covars, _ = T._quat_scale_to_covar_preci(quats, scales, compute_preci=False)
    radii, m2d, depths, conics, _ = T._fully_fused_projection(means, covars, viewmats, Ks, W, H)
    ys, xs = torch.meshgrid(torch.arange(H) + 0.5, torch.arange(W) + 0.5, indexing="ij")
    outs, alphas = [], []
    for c in range(viewmats.shape[0]):
        Tr = torch.ones(H, W)
        acc = torch.zeros(H, W, feats.shape[1] + 1)
        done = torch.zeros(H, W, dtype=torch.bool)
        for n in torch.argsort(depths[c]).tolist():
            if not (radii[c, n] > 0).all():
                continue
            dx, dy = xs - m2d[c, n, 0], ys - m2d[c, n, 1]
            a_, b_, c_ = conics[c, n]
            q = 0.5 * (a_ * dx * dx + c_ * dy * dy) + b_ * dx * dy
            al = torch.clamp_max(opac[n] * torch.exp(-q), 0.999)
            use = (q >= 0) & (al >= 1 / 255) & ~done
            nextT = Tr * (1 - al)
            stop = use & (nextT <= 1e-4)
            done = done | stop
            use = use & ~stop
            f = torch.cat([feats[n], depths[c, n : n + 1]])
            acc = acc + torch.where(use[..., None], (al * Tr)[..., None] * f, torch.zeros_like(acc))
            Tr = torch.where(use, nextT, Tr)
        outs.append(acc)
        alphas.append(1 - Tr)
    out, alpha = torch.stack(outs), torch.stack(alphas)[..., None]
    return out[..., :-1], alpha, out[..., -1:] / alpha.clamp(min=1e-10)


@pytest.mark.parametrize("method", METHODS)
def test_default_thresholds_match_gsplat_kernel_semantics(method):
    """Skip (alpha < 1/255), early stop (T <= 1e-4) and the tightened tile boxes change nothing."""
    args = _scene(n=60, seed=5)
    args[3] = torch.where(torch.arange(60) % 3 == 0, torch.full((60,), 0.99), args[3])  # opaque ones: early stops
    args[2] = args[2] * 2
    out = rasterize(*args, 48, 40, config=RasterConfig(method=method))
    ref = _kernel_reference(*args, 48, 40)
    no_stop = rasterize(*args, 48, 40, config=RasterConfig(transmittance_min=0.0, method=method))
    assert bool((no_stop[1] > out[1] + 1e-6).any())  # some pixels do stop early
    for a, b in zip(out, ref):
        _close(a, b, 1e-5)


def test_sh_degree1_render_matches_reference_colours():
    means, quats, scales, opac, _, viewmats, Ks = _scene(n=30)
    g = torch.Generator().manual_seed(9)
    sh = torch.randn(30, 4, 3, generator=g) * 0.5
    r_sh, a_sh, _ = rasterize(means, quats, scales, opac, sh, viewmats, Ks, 48, 40, sh_degree=1, config=ALL)
    campos = torch.linalg.inv(viewmats)[:, :3, 3]
    cols = torch.clamp_min(T._spherical_harmonics(1, means[None] - campos[:, None], sh[None].expand(2, -1, -1, -1)) + 0.5, 0)
    r_c, a_c, _ = rasterize(means, quats, scales, opac, cols, viewmats, Ks, 48, 40, config=ALL)
    _close(r_sh, r_c, 1e-5)
    assert float((r_sh[0] - r_sh[1]).abs().max()) > 0.01  # view dependence is visible


def test_small_batches_give_the_same_render():
    args = _scene(n=40)
    a = rasterize(*args, 48, 40, config=RasterConfig(method="tiles"))
    b = rasterize(*args, 48, 40, config=RasterConfig(method="tiles", budget=1))  # one tile per batch
    for x, y in zip(a, b):
        _close(x, y, 1e-6)


def _stop_scene(n=300, seed=7):
    """Many overlapping, partly opaque Gaussians: pixels stop early, some Gaussians have only stopped pixels."""
    args = _scene(n=n, seed=seed)
    args[3] = torch.where(torch.arange(n) % 4 == 0, torch.full((n,), 0.995), args[3])
    args[2] = args[2] * 1.5
    args[1][::7] = torch.tensor([1.0, 0.0, 0.0, 0.0])  # some axis-aligned, some very flat ones
    args[2][::5, 0] = 0.004
    return args


@pytest.mark.parametrize("cfg", [RasterConfig(), RasterConfig(chunk=1), RasterConfig(chunk=500),
                                 RasterConfig(alpha_min=0.0), RasterConfig(transmittance_min=0.0),
                                 RasterConfig(tile_size=8, chunk=2000)],
                         ids=["default", "chunk1", "chunk500", "no-skip", "no-stop", "tile8"])
def test_pairs_match_tiles_outputs_and_gradients(cfg):
    """The fast path (sparse pairs, depth chunks, early stop, analytic backward) against the dense autograd
    reference, at every chunk size (chunk=1: one Gaussian per chunk), with early stops and without."""
    args = _stop_scene()
    ins1 = [x.clone().requires_grad_() for x in args[:6]]
    ins2 = [x.clone().requires_grad_() for x in args[:6]]
    out1 = rasterize(*ins1, args[6], 48, 40, config=cfg)
    out2 = rasterize(*ins2, args[6], 48, 40, config=replace(cfg, method="tiles"))
    if cfg.transmittance_min > 0:
        assert float(out2[1].detach().max()) > 1 - 1e-3  # some pixels reach the early stop
    for a, b in zip(out1, out2):
        _close(a, b, 1e-5)
    for name, a, b in zip(["means", "quats", "scales", "opacities", "features", "viewmats"],
                          _grads(out1, ins1), _grads(out2, ins2)):
        assert float(b.abs().max()) > 0, name
        _close(a, b, 1e-4 * max(1.0, float(b.abs().max())))


def test_pairs_sh_and_background_match_tiles():
    means, quats, scales, opac, _, viewmats, Ks = _scene(n=30)
    sh = torch.randn(30, 4, 3, generator=torch.Generator().manual_seed(4)) * 0.5
    bg = torch.tensor([[0.1, 0.2, 0.3], [0.3, 0.2, 0.1]])
    a = rasterize(means, quats, scales, opac, sh, viewmats, Ks, 48, 40, sh_degree=1, backgrounds=bg)
    b = rasterize(means, quats, scales, opac, sh, viewmats, Ks, 48, 40, sh_degree=1, backgrounds=bg,
                  config=RasterConfig(method="tiles"))
    for x, y in zip(a, b):
        _close(x, y, 1e-5)


def test_pairs_nothing_visible_has_zero_gradients():
    args = _scene(n=5)
    args[0][:, 2] = -50.0  # behind both cameras: all culled
    ins = [x.clone().requires_grad_() for x in args[:5]]
    r, a, d = rasterize(*ins, args[5], args[6], 48, 40)
    assert float(a.abs().max()) == 0.0
    (r.sum() + a.sum() + d.sum()).backward()
    assert all(x.grad is None or float(x.grad.abs().max()) == 0.0 for x in ins)


@pytest.mark.parametrize("method", METHODS)
def test_gradcheck_float64(method):
    args = _scene(n=6, seed=2, dtype=torch.float64)
    args[3] = args[3].clamp(max=0.8)
    ins = [x.clone().requires_grad_() for x in args[:5]]

    def f(*xs):
        r, a, d = rasterize(*xs, args[5], args[6], 20, 18, config=replace(ALL, method=method))
        return r.sum(), (a * torch.linspace(0, 1, 20, dtype=torch.float64)).sum(), d.sum()

    assert torch.autograd.gradcheck(f, ins, eps=1e-6, atol=1e-5, rtol=1e-4)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA (gsplat's fast path)")
def test_cuda_fast_path_agrees_with_cpu():
    args = _scene(n=200)
    cpu = rasterize(*args, 48, 40, config=RasterConfig(backend="torch"))
    gpu = rasterize(*[x.cuda() for x in args], 48, 40, config=RasterConfig(backend="gsplat"))
    for a, b in zip(cpu, gpu):
        _close(a, b.cpu(), 1e-3)
