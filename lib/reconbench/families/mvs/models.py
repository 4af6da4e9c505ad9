"""The learned MVS networks: MVSNet, R-MVSNet, CasMVSNet (registered in registry.py, which holds
their options and the forward contract); batched prediction for every MVS model is in predict.py."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
import torch.nn.functional as F

from reconbench.families.mvs import modules as M
from reconbench.families.mvs.registry import CasMVSNetOptions, MVSNetOptions, RMVSNetOptions
from reconbench.geometry import scale_intrinsics


# ----------------------------------------------------------------------------- models

class _Padded(nn.Module):
    """Base: checks inputs, pads H, W to a multiple of `multiple` (bottom/right, intrinsics unchanged),
    runs `_forward`, crops every (B,H,W) output back."""

    multiple = 4

    @classmethod
    def build(cls, options: Any, dims: Any = None) -> "_Padded":
        """The registry's builder: the network from its typed options (the MVS family has no data dims)."""
        return cls(options)

    def forward(self, images, intrinsics, extrinsics, depth_min, depth_max) -> dict[str, torch.Tensor]:
        M.check_shapes(images, intrinsics, extrinsics, depth_min, depth_max)
        B, V, _, H, W = images.shape
        m = self.multiple
        ph, pw = (-H) % m, (-W) % m
        if ph or pw:
            images = F.pad(images.reshape(B * V, 3, H, W), (0, pw, 0, ph)).reshape(B, V, 3, H + ph, W + pw)
        out = self._forward(images, intrinsics, extrinsics, depth_min, depth_max)
        if ph or pw:
            out = {k: (v[..., :H, :W] if v.dim() >= 3 and v.shape[-2:] == (H + ph, W + pw) else v)
                   for k, v in out.items()}
        return out


class MVSNet(_Padded):
    """Yao et al. 2018: features at 1/4, variance cost volume over D fronto-parallel planes,
    3D U-Net, softmax, soft-argmin depth, probability-mass confidence, depth-residual refinement:
    on the upsampled depth with the full image (refine_resolution "full", the default here) or at the
    cost volume's resolution with the image resized to it, then upsampled ("cost", the paper's 1/4)."""

    def __init__(self, opt: MVSNetOptions):
        super().__init__()
        self.opt = opt
        self.features = M.FeatureNet(opt.feat_base, opt.feat_out, opt.feature_scale)
        self.regularize = M.CostRegNet3D(opt.feat_out, opt.reg_base)
        self.refiner = M.RefineNet(opt.refine_channels) if opt.refine else None

    def _forward(self, images, intrinsics, extrinsics, depth_min, depth_max):
        B, V, _, H, W = images.shape
        feats = self.features(images.flatten(0, 1)).unflatten(0, (B, V))            # (B,V,C,H/4,W/4)
        h, w = feats.shape[-2:]
        K = scale_intrinsics(intrinsics, w / W, h / H)
        hyp = M.plane_hypotheses(depth_min, depth_max, self.opt.num_depth, h, w)    # (B,D,h,w)
        cost = M.variance_cost_volume(feats, K, extrinsics, hyp)                   # (B,C,D,h,w)
        logits = self.regularize(cost)                                             # (B,D,h,w)
        prob = torch.softmax(logits, dim=1)
        depth_lo = M.soft_argmin(prob, hyp)
        conf_lo = M.probability_mass(prob, window=4)
        depth0 = M.upsample(depth_lo, H, W)
        out = {"depth_init": depth0, "confidence": M.upsample(conf_lo, H, W).clamp(0, 1), "prob": prob}
        if self.refiner is None:
            out["depth"] = depth0
        elif self.opt.refine_resolution == "cost":
            ref_lo = F.interpolate(images[:, 0], size=(h, w), mode="bilinear", align_corners=False, antialias=True)
            out["depth_refined_lo"] = self.refiner(ref_lo, depth_lo, depth_min, depth_max)
            out["depth"] = M.upsample(out["depth_refined_lo"], H, W)
        else:
            out["depth"] = self.refiner(images[:, 0], depth0, depth_min, depth_max)
        return out


class RMVSNet(_Padded):
    """Yao et al. 2019: 2D features, variance cost slices regularised one at a time along depth by
    stacked convolutional GRUs; trained as classification over hypotheses; winner-take-all depth.

    Options (registry.RMVSNetOptions; `RMVSNetOptions.paper()` is the published network): the
    features (MVSNet's tower or the paper's U-Net), a 2D conv before the GRUs, the cost negated,
    hypotheses uniform in depth or inverse depth, and the refinement: none, MVSNet's learned residual
    net, or the paper's variational refinement (modules.variational_refine, a per-image optimisation
    of the depth map at test time, no weights).

    The WTA depth may be refined below one hypothesis interval by the expectation over the winning
    hypothesis and its `subhypothesis_window` neighbours on each side (probabilities renormalised;
    0 = the paper's plain WTA): plain WTA quantises depth to (depth_max - depth_min) / num_depth,
    17 mm on our tabletops."""

    def __init__(self, opt: RMVSNetOptions):
        super().__init__()
        self.opt = opt
        if opt.features == "unet":
            self.features = M.UNetFeatures(opt.feat_base, opt.feat_out)
            self.multiple = 16
        else:
            self.features = M.FeatureNet(opt.feat_base, opt.feat_out)
        self.regularize = M.GRURegularizer(opt.feat_out, opt.gru_channels, pre_conv=opt.pre_conv,
                                           negate=opt.negate_cost)
        self.refiner = M.RefineNet(opt.refine_channels) if opt.refine == "learned" else None

    def hypotheses(self, depth_min, depth_max, h: int, w: int) -> torch.Tensor:
        """(B,D,h,w) hypotheses by the `sampling` option; D = train_num_depth while training (if set)."""
        D = self.opt.train_num_depth if self.training and self.opt.train_num_depth else self.opt.num_depth
        if self.opt.sampling == "inverse_depth":
            return M.inverse_depth_hypotheses(depth_min, depth_max, D, h, w)
        return M.plane_hypotheses(depth_min, depth_max, D, h, w)

    def _forward(self, images, intrinsics, extrinsics, depth_min, depth_max):
        B, V, _, H, W = images.shape
        feats = self.features(images.flatten(0, 1)).unflatten(0, (B, V))
        h, w = feats.shape[-2:]
        K = scale_intrinsics(intrinsics, w / W, h / H)
        hyp = self.hypotheses(depth_min, depth_max, h, w)
        logits = self.regularize(
            (M.variance_cost_slice(feats, K, extrinsics, hyp[:, d]) for d in range(hyp.shape[1])))  # (B,D,h,w)
        prob = torch.softmax(logits, dim=1)
        idx = prob.argmax(dim=1, keepdim=True)                                       # winner-take-all
        depth_lo = M.local_expectation(prob, hyp, idx[:, 0], self.opt.subhypothesis_window)
        conf_lo = M.probability_mass(prob, window=4, center=idx[:, 0].to(prob.dtype))
        depth0 = M.upsample(depth_lo, H, W)
        out = {"logits": logits, "hypotheses": hyp, "depth_init": depth0,
               "confidence": M.upsample(conf_lo, H, W).clamp(0, 1)}
        if self.refiner is not None:
            # WTA is not differentiable: the refinement learns from its own L1 loss on a detached input
            out["depth"] = out["depth_learned"] = self.refiner(images[:, 0], depth0.detach(), depth_min, depth_max)
        elif self.opt.refine == "variational" and not self.training and self.opt.variational_iters > 0:
            # the paper refines at test time; training sees the cross-entropy only
            o = self.opt
            out["depth"], _ = M.variational_refine(depth0, images, intrinsics, extrinsics, depth_min, depth_max,
                                                   o.variational_iters, o.variational_lr, o.variational_smooth,
                                                   o.variational_sigma)
        else:
            out["depth"] = depth0
        return out


class CasMVSNet(_Padded):
    """Gu et al. 2020: FPN features; stage s = 1, 2, 3 builds a cost volume at 1/4, 1/2, full resolution with
    `hypotheses[s]` per-pixel hypotheses spaced `interval_ratios[s]` finest intervals around the
    previous stage's (upsampled) depth; 3D U-Net + soft-argmin per stage; loss summed over stages,
    each at full resolution or at the stage's own (`loss_resolution`; the paper's is "stage").
    Confidence: the product over stages of each stage's probability mass around its estimate."""

    def __init__(self, opt: CasMVSNetOptions):
        super().__init__()
        self.opt = opt
        self.features = M.FPNFeatures(opt.feat_base, len(opt.hypotheses))   # stages at 1/4, 1/2, 1
        self.regularize = nn.ModuleList(M.CostRegNet3D(c, opt.reg_base) for c in self.features.out_channels)

    def _forward(self, images, intrinsics, extrinsics, depth_min, depth_max):
        B, V, _, H, W = images.shape
        feats = self.features(images.flatten(0, 1))                                 # coarse to fine
        interval = (depth_max - depth_min) / self.opt.num_depth                      # (B,) finest interval
        out: dict[str, torch.Tensor] = {}
        depth_prev = None
        for s, (f, D, ratio) in enumerate(zip(feats, self.opt.hypotheses, self.opt.interval_ratios)):
            f = f.unflatten(0, (B, V))
            h, w = f.shape[-2:]
            K = scale_intrinsics(intrinsics, w / W, h / H)
            if depth_prev is None:
                hyp = M.plane_hypotheses(depth_min, depth_max, D, h, w)
            else:
                cur = M.upsample(depth_prev.detach(), h, w)
                hyp = M.range_hypotheses(cur, interval * ratio, D, depth_min, depth_max)
            cost = M.variance_cost_volume(f, K, extrinsics, hyp)
            prob = torch.softmax(self.regularize[s](cost), dim=1)
            depth_prev = M.soft_argmin(prob, hyp)
            out[f"depth_stage{s + 1}_lo"] = depth_prev                     # at the stage's own resolution
            out[f"depth_stage{s + 1}"] = M.upsample(depth_prev, H, W)
            # a stage's probability mass near its estimate, over at most half its hypotheses (with 4
            # hypotheses a 4-wide window would always hold all the mass)
            mass = M.upsample(M.probability_mass(prob, window=max(1, min(4, D // 2))), H, W)
            conf = mass if s == 0 else conf * mass
        out["depth"] = out[f"depth_stage{len(feats)}"]
        out["confidence"] = conf.clamp(0, 1)           # product over stages: every stage must be sure
        return out


def model_device(model) -> torch.device:
    """Where a model's parameters live (the CPU for a model without any, e.g. the plane sweep)."""
    p = next(model.parameters(), None) if isinstance(model, nn.Module) else None
    return p.device if p is not None else torch.device("cpu")
