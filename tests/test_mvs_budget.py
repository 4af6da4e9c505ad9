"""The MVS training-budget curve: crossing step, the report's lines and figure (known answers)."""

from __future__ import annotations

import json

from reconbench.families.mvs import report as R
from reconbench.families.mvs.curve import crossing_step, settled_step


def _rec(run, overalls, base=0.004, steps_every=100, config_hash="h1"):
    pts = [{"step": (i + 1) * steps_every, "overall": o, "train_seconds": (i + 1) * 10.0, "fscore": 0.5, "mae": 0.02}
           for i, o in enumerate(overalls)]
    return {"run": run, "model": run, "baseline": {"overall": base}, "points": pts,
            "crossing_step": crossing_step(pts, base), "steps": len(pts) * steps_every, "every": steps_every,
            "lr": 1e-3, "lr_schedule": "constant", "batch_size": 2, "threads": 1, "sec_per_step": 0.1,
            "config_hash": config_hash}


def test_crossing_step_is_the_first_point_below_the_baseline():
    pts = [{"step": 100, "overall": 0.006}, {"step": 200, "overall": float("nan")}, {"step": 300, "overall": 0.0039},
           {"step": 400, "overall": 0.0041}]
    assert crossing_step(pts, 0.004) == 300
    assert crossing_step(pts, 0.003) is None
    assert crossing_step([], 0.004) is None
    assert settled_step(pts, 0.004) is None          # the last point is above again
    assert settled_step(pts[:3], 0.004) == 300
    assert settled_step(pts + [{"step": 500, "overall": 0.001}], 0.0045) == 300   # 0.0041 < 0.0045 too


def test_budget_lines_say_where_each_run_crosses():
    curves = {"mvsnet": _rec("mvsnet", [0.006, 0.0045, 0.0038]), "rmvsnet": _rec("rmvsnet", [0.009, 0.007]),
              "casmvsnet": _rec("casmvsnet", [0.0039, 0.0042, 0.0037, 0.0036])}
    metrics = {"mvsnet": {"model": "mvsnet", "overall": 0.0045, "train": {"steps": 200, "seconds": 60.0}}}
    lines = R.budget_lines(curves, metrics, {"mvsnet": "h1", "rmvsnet": "other"})
    mv, rm, cas = lines
    assert "between steps 0 and 100" in cas and "stays below it from step 300 on" in cas
    assert "stays below" not in mv
    assert "between steps 200 and 300" in mv and "3.80 mm at 300" in mv
    assert "about 2 min of training at this run's 0.30 s/step" in mv      # 300 steps * 60 s / 200 steps
    assert "this run: 200 steps, 4.50 mm" in mv and "rerun the benchmark" not in mv
    assert "does not cross" in rm and "best 7.00 mm at step 200" in rm and "rerun the benchmark" in rm


def test_report_section_reads_curves_and_draws_the_figure(tmp_path):
    root = tmp_path / "repo"
    (root / R.CURVES).mkdir(parents=True)
    (root / R.CURVES / "mvsnet.json").write_text(json.dumps(_rec("mvsnet", [0.006, 0.0035])))
    (root / R.CURVES / "broken.json").write_text("{not json")
    curves = R.load_curves(root)
    assert list(curves) == ["mvsnet"]
    R.budget_figure(curves, {"mvsnet": {"overall": 0.005, "train": {"steps": 100}}}, tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 5000


def test_claims_compare_casmvsnet_with_full_resolution_mvsnet():
    metrics = {"plane_sweep": {"model": "plane_sweep", "overall": 0.004},
               "mvsnet": {"model": "mvsnet", "overall": 0.0039, "peak_mem_mb": 300.0, "sec_per_view": 0.15,
                          "full_res_bench": {"peak_mem_mb": 900.0, "forward_mem_mb": 600.0, "sec_per_view": 2.0}},
               "casmvsnet": {"model": "casmvsnet", "overall": 0.0041, "peak_mem_mb": 330.0, "forward_mem_mb": 100.0,
                             "sec_per_view": 0.3}}
    lines = R.claims(metrics)
    assert any("mvsnet beats" in x and "**holds**" in x for x in lines)
    assert any("casmvsnet beats" in x and "**does not hold**" in x for x in lines)
    assert any(x.startswith("- CasMVSNet uses less peak memory") and "does not hold" in x for x in lines)
    full = [x for x in lines if "equal final resolution" in x]
    assert len(full) == 3 and all("**holds**" in x for x in full)
    assert "(330.000 vs 900.000)" in full[0]


def test_measure_refuses_an_ablation_option_the_model_does_not_have(tmp_path):
    import pytest

    from reconbench.config import REPO_ROOT, section
    from reconbench.families.mvs.config import MVSConfig
    from reconbench.families.mvs.curve import measure

    cfg = section(MVSConfig, "mvs", REPO_ROOT / "params.yaml", "tiny")
    with pytest.raises(ValueError, match=r"\['lable'\] are not options of rmvsnet; valid: .*'label'"):
        measure(cfg, "rmvsnet", tmp_path, tmp_path, tmp_path, steps=1, every=1, options={"lable": "nearest"})


def test_study_lines_tabulate_the_schedule_runs_and_the_ablations(tmp_path):
    folder = tmp_path / R.STUDY
    folder.mkdir(parents=True)

    def rec(run, overall, lr=1e-3, schedule="cosine", batch=2, steps=300, options=None):
        r = _rec(run, [0.02, overall], base=0.0065, steps_every=steps // 2)
        return {**r, "lr": lr, "lr_schedule": schedule, "batch_size": batch, "steps": steps,
                "options_changed": options or {}}

    recs = {"rmvsnet_cosine": rec("rmvsnet", 0.0098), "rmvsnet_constant": rec("rmvsnet", 0.0090, schedule="constant"),
            "rmvsnet_b4": rec("rmvsnet", 0.0110, batch=4, steps=150),
            "rmvsnet_label": rec("rmvsnet", 0.0120, options={"label": "nearest"})}
    for name, r in recs.items():
        (folder / f"{name}.json").write_text(json.dumps(r))
    (folder / "refine_ablation.json").write_text(json.dumps({"runs": {
        "rmvsnet": {"refine": "learned", "exact": True, "steps": 300,
                    "with": {"overall": 0.0098, "mae": 0.040}, "without": {"overall": 0.0095, "mae": 0.041}},
        "mvsnet": {"refine": True, "exact": False, "steps": 2500,
                   "with": {"overall": 0.0050, "mae": 0.017}, "without": {"overall": 0.0052, "mae": 0.018}}}}))
    text = "\n".join(R.study_lines(tmp_path))
    assert "equal in every row" in text                        # 300 x 2 = 150 x 4 = 600 samples
    # the ablation row is not a schedule
    assert (r"(rmvsnet, 600 training samples): best rmvsnet\_constant at 9.00 mm (range 9.00-11.00 mm over 3 "
            r"settings); below the plane sweep's 6.50 mm: **does not hold**") in text
    assert r"label=nearest instead of the run's own option: overall 12.00 vs 9.80 mm (rmvsnet\_cosine)" in text
    assert "the run's own setting is **better**" in text
    assert "Refinement helps rmvsnet (learned): **does not hold** (overall 9.80 with vs 9.50 mm without)" in text
    assert "Refinement helps mvsnet (learned): **holds**" in text
    assert r"| rmvsnet\_b4 | rmvsnet | 150 | 4 | 600 |" in text
    (folder / "rmvsnet_long.json").write_text(json.dumps(rec("rmvsnet", 0.006, batch=4, steps=300)))
    text = "\n".join(R.study_lines(tmp_path))
    assert "**not equal across rows**" in text
    assert r"(rmvsnet, 1200 training samples): rmvsnet\_long at 6.00 mm; below the plane sweep's 6.50 mm: **holds**" in text
    assert "range 9.00-11.00 mm over 3 settings" in text      # the longer run is not among the 600-sample ones
    assert R.study_lines(tmp_path / "nothing") == []


def test_evaluate_records_what_the_report_reads_of_the_settings():
    """evaluate@mvs writes each learned run's lr and curve hash into its metrics; the report reads them
    there (run_settings), not from params."""
    from reconbench.config import REPO_ROOT, section
    from reconbench.families.mvs.config import MVSConfig
    from reconbench.families.mvs.evaluate import curve_config_hash, run_record

    cfg = section(MVSConfig, "mvs", REPO_ROOT / "params.yaml", "tiny")
    metrics = {name: {"model": run.model, **run_record(cfg, name)} for name, run in cfg.models.items()}
    learned = {name for name, run in cfg.models.items() if run.learned}
    assert learned and set(R.run_settings(metrics, "lr")) == set(R.run_settings(metrics, "curve_hash")) == learned
    for name in learned:
        assert metrics[name]["lr"] == cfg.models[name].train.lr
        assert metrics[name]["curve_hash"] == curve_config_hash(cfg, name)
