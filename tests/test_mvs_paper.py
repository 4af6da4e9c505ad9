"""The MVS papers' options (registry.py): R-MVSNet as published, CasMVSNet's per-stage loss, MVSNet's
refinement at the cost volume's resolution. Known answers on tiny inputs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reconbench.families.mvs import losses as L
from reconbench.families.mvs import modules as M
from reconbench.families.mvs.registry import MODELS, CasMVSNetOptions, MVSNetOptions, RMVSNetOptions
from test_mvs_models import plane_sample, tensors, toy_samples


TINY_R = {"num_depth": 12, "feat_base": 4, "feat_out": 8, "gru_channels": [4, 2], "refine_channels": 8}


def test_inverse_depth_hypotheses_are_uniform_in_inverse_depth():
    hyp = M.inverse_depth_hypotheses(torch.tensor([0.5, 2.0]), torch.tensor([10.0, 4.0]), 7, 3, 2)
    assert hyp.shape == (2, 7, 3, 2)
    d = hyp[:, :, 1, 1].double()
    assert torch.allclose(d[:, 0], torch.tensor([0.5, 2.0], dtype=torch.float64))
    assert torch.allclose(d[:, -1], torch.tensor([10.0, 4.0], dtype=torch.float64), rtol=1e-6)
    step = (1 / d).diff(dim=1)                                 # constant per sample: (1/dmax - 1/dmin) / 6
    want = torch.tensor([(1 / 10 - 1 / 0.5) / 6, (1 / 4 - 1 / 2) / 6], dtype=torch.float64)[:, None].expand(-1, 6)
    assert torch.allclose(step, want, rtol=1e-5)
    assert bool((d.diff(dim=1) > 0).all())                     # depth increases along D, gaps widen
    assert bool((d.diff(dim=1).diff(dim=1) > 0).all())


def test_rmvsnet_inverse_sampling_option_changes_the_hypotheses():
    s = toy_samples(1, V=3, H=32, W=32, seed=8)
    model = MODELS["rmvsnet"].create({**TINY_R, "sampling": "inverse_depth", "refine": "none"})
    with torch.no_grad():
        hyp = model(*tensors(s))["hypotheses"][0, :, 0, 0].double()
    lo, hi = float(s["depth_min"][0]), float(s["depth_max"][0])
    assert torch.allclose(1 / hyp, torch.linspace(1 / lo, 1 / hi, 12, dtype=torch.float64), rtol=1e-5)


def test_rmvsnet_trains_at_train_num_depth_and_tests_at_num_depth():
    """The paper's D = 128 for training, 512 at test over the same range: the same weights sweep either count."""
    s = toy_samples(1, V=3, H=32, W=32, seed=8)
    model = MODELS["rmvsnet"].create({**TINY_R, "train_num_depth": 5, "refine": "none"})
    lo, hi = float(s["depth_min"][0]), float(s["depth_max"][0])
    out = model(*tensors(s))                                     # training mode
    assert out["logits"].shape[1] == 5
    assert torch.allclose(out["hypotheses"][0, :, 0, 0], torch.linspace(lo, hi, 5), rtol=1e-5)
    batch = {k: torch.as_tensor(s[k]) for k in ("depth_gt", "depth_min", "depth_max")}
    loss, _ = L.loss_for("rmvsnet", model.opt)(out, batch)
    loss.backward()
    assert all(p.grad is not None for p in model.regularize.parameters())
    model.eval()
    with torch.no_grad():
        assert model(*tensors(s))["logits"].shape[1] == 12
    # 0 = train at num_depth
    assert MODELS["rmvsnet"].create({**TINY_R, "refine": "none"})(*tensors(s))["logits"].shape[1] == 12


def test_two_hot_targets_on_non_uniform_hypotheses():
    hyp = torch.tensor([1.0, 1.25, 2.0, 4.0])[None, :, None, None].expand(1, 4, 1, 4)
    gt = torch.tensor([[[1.5, 3.0, 0.5, 4.0]]])
    t = L.two_hot_targets(gt, hyp)
    # 1.5 = 1.25 + (2.0 - 1.25) / 3: mass 2/3 on 1.25, 1/3 on 2.0; 3.0 halfway between 2 and 4
    assert torch.allclose(t[0, :, 0, 0], torch.tensor([0.0, 2 / 3, 1 / 3, 0.0]))
    assert torch.allclose(t[0, :, 0, 1], torch.tensor([0.0, 0.0, 0.5, 0.5]))
    assert torch.allclose((t * hyp).sum(1), torch.tensor([[[1.5, 3.0, 1.0, 4.0]]]))
    labels, valid = L.hypothesis_labels(gt, hyp)
    assert labels.tolist() == [[[1, 2, 0, 3]]] and valid.tolist() == [[[True, True, False, True]]]


def test_unet_features_shape_and_bad_size():
    net = M.UNetFeatures(base=4, out=8)
    assert net(torch.rand(2, 3, 32, 48)).shape == (2, 8, 8, 12)
    with pytest.raises(ValueError, match="divisible by 16"):
        net(torch.rand(1, 3, 24, 32))


def test_gru_regularizer_negation_and_pre_conv():
    torch.manual_seed(0)
    slices = [torch.randn(1, 6, 5, 7) for _ in range(4)]
    plain = M.GRURegularizer(6, [4, 2])
    neg = M.GRURegularizer(6, [4, 2], negate=True)
    neg.load_state_dict(plain.state_dict())
    assert torch.allclose(neg(iter(slices)), plain(iter([-c for c in slices])))   # the GRUs see -C
    pre = M.GRURegularizer(6, [4, 2], pre_conv=True)
    assert pre.pre.in_channels == 6 and pre.pre.out_channels == 4 and pre.cells[0].gates.in_channels == 4 + 4
    assert pre(iter(slices)).shape == (1, 4, 5, 7)


def test_variational_refinement_lowers_its_energy_and_the_error():
    """A textured fronto-parallel plane at depth 1 seen by 3 cameras (64 x 80, sources 0.1 to either
    side: 5 px of disparity): a depth map off by a smooth bump (up to 6% of depth) is pulled back
    towards the plane. Measured: energy 0.36 -> 0.30, mean error 27 -> 13 mm."""
    s = plane_sample(1.0, H=64, W=80, V=3, baseline=0.1)
    images, K, E, dmin, dmax = tensors(s)
    v, u = torch.meshgrid(torch.arange(64.0), torch.arange(80.0), indexing="ij")
    bump = 0.06 * torch.exp(-((u - 40) ** 2 + (v - 32) ** 2) / (2 * 16.0 ** 2))
    init = (1.0 + bump)[None]
    refined, energies = M.variational_refine(init, images, K, E, dmin, dmax, iters=60, lr=0.002)
    assert len(energies) == 61 and energies[-1] < 0.9 * energies[0]
    inner = (slice(None), slice(8, -8), slice(10, -10))         # away from where sources stop seeing the plane
    err0 = float((init - 1.0)[inner].abs().mean())
    err1 = float((refined - 1.0)[inner].abs().mean())
    assert err1 < 0.7 * err0, (err0, err1)
    # stays in the sample's range and is deterministic
    assert float(refined.min()) >= float(dmin) and float(refined.max()) <= float(dmax)
    a, _ = M.variational_refine(init, images, K, E, dmin, dmax, iters=3)
    b, _ = M.variational_refine(init, images, K, E, dmin, dmax, iters=3)
    assert torch.equal(a, b)


def test_variational_energy_is_lowest_at_the_true_plane():
    s = plane_sample(1.0, H=32, W=40, V=3, baseline=0.1)
    images, K, E, dmin, dmax = tensors(s)
    span = dmax - dmin
    # constant depth maps: no smoothness cost, the photometric term alone (measured 1.34, 1.21, 1.15, 1.15,
    # 1.18: 32 x 40 images alias the texture, so the minimum is shallow, and border pixels cost 1)
    e = [float(M.variational_energy(torch.full((1, 32, 40), d), images, K, E, span, 1000.0, 1.0))
         for d in (0.9, 0.95, 1.0, 1.05, 1.1)]
    assert int(np.argmin(e)) == 2 and min(e[0], e[4]) > e[2] + 0.02


def test_rmvsnet_paper_refines_at_test_time_only():
    s = toy_samples(1, V=3, H=32, W=32, seed=9)
    model = MODELS["rmvsnet"].create(RMVSNetOptions.paper(**TINY_R, variational_iters=5))
    assert model.refiner is None and isinstance(model.features, M.UNetFeatures) and model.regularize.negate
    out = model(*tensors(s))                                    # training mode: WTA depth, CE only
    assert out["depth"] is out["depth_init"]
    batch = {k: torch.as_tensor(s[k]) for k in ("depth_gt", "depth_min", "depth_max")}
    loss, m = L.loss_for("rmvsnet", model.opt)(out, batch)
    assert float(loss.detach()) == pytest.approx(m["ce"], rel=1e-6)
    # plain WTA (subhypothesis_window 0): the low-res depth is the winning hypothesis itself
    prob = torch.softmax(out["logits"], 1)
    wta = torch.gather(out["hypotheses"], 1, prob.argmax(1, keepdim=True))[:, 0]
    assert torch.allclose(M.local_expectation(prob, out["hypotheses"], prob.argmax(1), 0), wta)
    model.eval()
    with torch.no_grad():
        out_eval = model(*tensors(s))
    assert out_eval["depth"] is not out_eval["depth_init"]
    assert not torch.allclose(out_eval["depth"], out_eval["depth_init"])
    # the variational depth is not trained: the loss stays the cross-entropy (a learned refinement adds its L1)
    loss_eval, m_eval = L.loss_for("rmvsnet", model.opt)(out_eval, batch)
    assert float(loss_eval) == pytest.approx(m_eval["ce"], rel=1e-6)
    learned = {**out_eval, "depth_learned": out_eval["depth_init"] + 0.01}
    assert float(L.rmvsnet_loss(learned, batch, 1.0, "nearest")[0]) > m_eval["ce"] + 1e-3


def test_cascade_stage_losses_at_each_stage_resolution():
    s = toy_samples(2, V=3, H=32, W=40, seed=10)
    opt = {"num_depth": 16, "hypotheses": [8, 4, 4], "interval_ratios": [2.0, 1.0, 0.5], "feat_base": 4,
           "reg_base": 4, "loss_resolution": "stage"}
    model = MODELS["casmvsnet"].create(opt)
    out = model(*tensors(s))
    assert out["depth_stage1_lo"].shape == (2, 8, 10)
    assert out["depth_stage2_lo"].shape == (2, 16, 20)
    assert out["depth_stage3_lo"].shape == (2, 32, 40)
    batch = {k: torch.as_tensor(s[k]) for k in ("depth_gt", "depth_min", "depth_max")}
    loss, parts = L.loss_for("casmvsnet", model.opt)(out, batch)
    # stage 1's term by hand: GT pixel nearest each 1/4-res pixel centre (rows 4i+1.5 -> 4i+2 rounded,
    # i.e. index floor((i + 0.5) * 4)), valid pixels only
    gt = batch["depth_gt"][:, 2::4, 2::4]
    d = out["depth_stage1_lo"].detach()
    ok = torch.isfinite(gt) & (gt >= batch["depth_min"][:, None, None]) & (gt <= batch["depth_max"][:, None, None])
    want = float((d - torch.nan_to_num(gt)).abs()[ok].mean())
    assert parts["l1_stage1"] == pytest.approx(want, rel=1e-5)
    assert float(loss.detach()) == pytest.approx(0.5 * parts["l1_stage1"] + parts["l1_stage2"] + 2 * parts["l1_stage3"],
                                        rel=1e-5)
    loss.backward()
    full = L.casmvsnet_loss(out, batch, (0.5, 1.0, 2.0), "full")[1]
    assert full["l1_stage1"] != pytest.approx(parts["l1_stage1"], rel=1e-4)   # a different loss
    assert full["l1_stage3"] == pytest.approx(parts["l1_stage3"], rel=1e-5)   # the same at full resolution


def test_cascade_paper_configuration_runs():
    opt = CasMVSNetOptions(num_depth=192, hypotheses=[48, 32, 8], interval_ratios=[4.0, 2.0, 1.0], feat_base=4,
                           reg_base=4, loss_resolution="stage")
    s = toy_samples(1, V=3, H=32, W=32, seed=11)
    with torch.no_grad():
        out = MODELS["casmvsnet"].create(opt)(*tensors(s))
    lo, hi = float(s["depth_min"][0]), float(s["depth_max"][0])
    assert torch.isfinite(out["depth"]).all()
    assert float(out["depth"].min()) >= lo - 1e-5 and float(out["depth"].max()) <= hi + 1e-5


def test_mvsnet_refinement_at_the_cost_resolution():
    s = toy_samples(1, V=3, H=32, W=40, seed=12)
    opt = {"num_depth": 16, "feat_base": 4, "feat_out": 8, "reg_base": 4, "refine_channels": 8,
           "refine_resolution": "cost"}
    model = MODELS["mvsnet"].create(opt)
    out = model(*tensors(s))
    assert out["depth_refined_lo"].shape == (1, 8, 10)
    # the refinement starts as the identity: its output is the upsampled initial depth
    assert torch.allclose(out["depth"], out["depth_init"], atol=1e-6)
    batch = {k: torch.as_tensor(s[k]) for k in ("depth_gt", "depth_min", "depth_max")}
    loss, m = L.mvsnet_loss(out, batch)
    assert float(loss.detach()) == pytest.approx(m["l1_init"] + float(L.stage_l1(out["depth_refined_lo"], batch).detach()),
                                                 rel=1e-5)


@pytest.mark.parametrize("cls,kw,match", [
    (RMVSNetOptions, {"features": "resnet"}, "features"),
    (RMVSNetOptions, {"sampling": "log"}, "sampling"),
    (RMVSNetOptions, {"refine": "bilateral"}, "refine"),
    (RMVSNetOptions, {"variational_lr": 0.0}, "variational"),
    (RMVSNetOptions, {"train_num_depth": 1}, "train_num_depth"),
    (CasMVSNetOptions, {"loss_resolution": "half"}, "loss_resolution"),
    (MVSNetOptions, {"refine_resolution": "quarter"}, "refine_resolution"),
])
def test_bad_paper_options_raise(cls, kw, match):
    with pytest.raises(ValueError, match=match):
        cls(**kw)


def test_report_lists_the_departures_each_run_keeps():
    import dataclasses

    from reconbench.families.mvs import report as R

    opts = lambda o: dataclasses.asdict(o)
    metrics = {"rmvsnet": {"model": "rmvsnet", "options": opts(RMVSNetOptions())},
               "rmvsnet_paper": {"model": "rmvsnet", "options": opts(RMVSNetOptions.paper(feat_out=32))},
               "casmvsnet": {"model": "casmvsnet", "options": opts(CasMVSNetOptions(
                   num_depth=192, hypotheses=[48, 32, 8], interval_ratios=[4.0, 2.0, 1.0], loss_resolution="stage"))},
               "mvsnet": {"model": "mvsnet", "options": opts(MVSNetOptions())}}
    lines = {ln.split(" (")[0][2:]: ln for ln in R.departures(metrics) if ln.startswith("- ") and "(" in ln[:40]}
    variant, paper = lines["rmvsnet"], lines[r"rmvsnet\_paper"]          # run names are markdown-escaped
    for text in ("U-Net", "no 2D conv", "not negated", "two-hot", "sub-hypothesis", "refinement learned"):
        assert text in variant and text not in paper, text
    assert "variational refinement simplified" in paper and "D = 48" in paper
    assert "casmvsnet" not in lines            # at the paper's hypotheses with per-stage losses: nothing left
    assert "at 1/4" in lines["mvsnet"] and "D = 48" in lines["mvsnet"]
    assert not any("learning rate" in ln for ln in lines.values())     # no lrs given: nothing said
    lrs = {"rmvsnet": 0.005, "mvsnet": 0.001, "casmvsnet": 0.003}
    lines = {ln.split(" (")[0][2:]: ln for ln in R.departures(metrics, lrs) if ln.startswith("- ") and "(" in ln[:40]}
    assert "learning rate 0.005 (paper 0.001;" in lines["rmvsnet"] and "learning rate" not in lines["mvsnet"]
    assert "learning rate 0.003" in lines["casmvsnet"] and r"rmvsnet\_paper" in lines


def test_claims_compare_the_first_run_of_a_model():
    from reconbench.families.mvs import report as R

    metrics = {"plane_sweep": {"model": "plane_sweep", "overall": 0.004},
               "mvsnet": {"model": "mvsnet", "overall": 0.0039, "peak_mem_mb": 300.0},
               "rmvsnet": {"model": "rmvsnet", "overall": 0.005, "peak_mem_mb": 200.0},
               "rmvsnet_paper": {"model": "rmvsnet", "overall": 0.0035, "peak_mem_mb": 400.0}}
    text = "\n".join(R.claims(metrics))
    assert r"rmvsnet\_paper beats the plane-sweep baseline in overall error: **holds**" in text
    assert "rmvsnet beats the plane-sweep baseline in overall error: **does not hold**" in text
    assert "R-MVSNet uses less peak memory (MB) than MVSNet: **holds** (200.000 vs 300.000)" in text
    # a run whose fusion kept no point has no overall error: not a loss, not a win
    text = "\n".join(R.claims({**metrics, "mvsnet": {"model": "mvsnet", "overall": None}}))
    assert "mvsnet beats the plane-sweep baseline in overall error: **not measured** (n/a mm" in text


def test_report_reads_the_memory_against_d_results(tmp_path):
    import json

    from reconbench.families.mvs import report as R

    rows = [{"model": m, "D": d, "forward_mem_mb": mb} for m, d, mb in
            [("mvsnet", 32, 50.0), ("mvsnet", 256, 250.0), ("rmvsnet", 32, 40.0), ("rmvsnet", 256, 42.0)]]
    (tmp_path / R.MEMORY_D).mkdir(parents=True)
    (tmp_path / R.MEMORY_D / "192x256.json").write_text(json.dumps({"height": 192, "width": 256, "views": 3,
                                                                    "threads": 1, "rows": rows}))
    text = "\n".join(R.memory_d_lines(tmp_path))
    assert "| mvsnet | 50.0 | 250.0 | x5.00 |" in text and "| rmvsnet | 40.0 | 42.0 | x1.05 |" in text
    assert "**holds** (x1.05 vs x5.00)" in text
    assert R.memory_d_lines(tmp_path / "nothing") == []


def test_rmvsnet_paper_prediction_does_not_depend_on_batch():
    """The variational refinement optimises each sample's depth map on its own energy (Adam is per
    element), so batching samples together changes nothing."""
    from reconbench.families.base import build_model
    from reconbench.families.mvs.predict import predict
    from reconbench.families.mvs.registry import ModelRunConfig

    s = toy_samples(3, V=3, H=32, W=32, seed=13)
    run = ModelRunConfig(model="rmvsnet", options={**TINY_R, "features": "unet", "pre_conv": True, "negate_cost": True,
                                                   "refine": "variational", "label": "nearest",
                                                   "subhypothesis_window": 0, "variational_iters": 4})
    model = build_model(run, None)
    d1, c1 = predict(model, s, batch_size=1)
    d3, c3 = predict(model, s, batch_size=3)
    assert np.allclose(d1, d3, atol=1e-4) and np.allclose(c1, c3, atol=1e-5)


def test_seed_accuracy_claims_follow_the_numbers():
    from reconbench.families.mvs import report as R

    opts = {"refine": "learned", "label": "two_hot", "num_depth": 48}
    metrics = {
        "plane_sweep": {"model": "plane_sweep", "acc": 0.004, "comp": 0.004, "overall": 0.004},
        "casmvsnet": {"model": "casmvsnet", "acc": 0.0038, "comp": 0.003, "overall": 0.0034, "options": {}},
        "rmvsnet": {"model": "rmvsnet", "acc": 0.003, "comp": 0.0039, "overall": 0.00345, "options": opts},
        "rmvsnet_norefine": {"model": "rmvsnet", "acc": 0.003, "comp": 0.005, "overall": 0.004,
                             "options": {**opts, "refine": "none"}},
    }
    text = "\n".join(R.seed_accuracy_claims(metrics))
    assert "casmvsnet vs rmvsnet overall **holds** (3.40 vs 3.45 mm)" in text
    assert "casmvsnet vs rmvsnet\\_norefine overall **holds**" in text
    # casmvsnet: completeness 25% better, accuracy 5%: holds; rmvsnet: accuracy 25%, completeness 2.5%: not
    assert "(seed): casmvsnet **holds** (gain over the plane sweep: completeness +25.0%, accuracy +5.0%)" in text
    assert "(seed): rmvsnet **does not hold** (gain over the plane sweep: completeness +2.5%, accuracy +25.0%)" in text
    assert "Ablation of `refine` (rmvsnet): rmvsnet (learned) 3.45 mm vs rmvsnet\\_norefine (none) 4.00 mm" in text
    assert "Ablation of `label` (seed): **not measured**" in text
    assert R.seed_accuracy_claims({}) == ["- Ablation of `refine` (seed): **not measured** in this profile (no two "
                                          "runs of one model differ in `refine` alone).",
                                          "- Ablation of `label` (seed): **not measured** in this profile (no two "
                                          "runs of one model differ in `label` alone)."]


def test_cut_table_shows_each_cut_relative_to_the_plane_sweep():
    from reconbench.families.mvs import report as R

    metrics = {"plane_sweep": {"model": "plane_sweep", "by_cut": {"20mm": {"comp": 0.005, "overall": 0.004},
                                                                  "100mm": {"comp": 0.017, "overall": 0.010}}},
               "mvsnet": {"model": "mvsnet", "by_cut": {"20mm": {"comp": 0.0049, "overall": 0.00396},
                                                        "100mm": {"comp": 0.009, "overall": 0.006}}}}
    lines = R.cut_table(metrics, ["plane_sweep", "mvsnet"], {"mvsnet": 100})
    text = "\n".join(lines)
    assert "Comp. @20mm cut" in text and text.index("@20mm") < text.index("@100mm")   # cuts in numeric order
    assert "| mvsnet | 100 | 4.90 | 3.96 (-1.0%) | 9.00 | 6.00 (-40.0%) |" in text
    assert "| plane\\_sweep | - | 5.00 | 4.00 | 17.00 | 10.00 |" in text
    assert R.cut_table({"x": {"model": "mvsnet"}}, ["x"], {}) == []
