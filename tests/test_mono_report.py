"""The mono_depth report section on hand-written metrics: verdicts follow the numbers, user-named runs are
escaped, unequal budgets are bold, and the seed's NYU and Make3D reference tables appear."""

from pathlib import Path
from types import SimpleNamespace

from reconbench.families.mono_depth import report

DEPTH = dict(abs_rel=0.3, sq_rel=0.1, rmse=1.0, rmse_log=0.4, log10=0.1, delta1=0.5, delta2=0.8, delta3=0.9)


def _depth(abs_rel_ms: float, real: dict[str, float], model: str, steps: int = 100) -> dict:
    return {**DEPTH, "model": model, "loss": "si_log", "steps": steps, "parameters": 1000,
            "ms_per_sample": 2.0 if model == "eigen" else 5.0, "peak_mem_mb": 300.0,
            "bench": {"width": 64, "height": 48, "batch": 16},
            "median_scaled": {**DEPTH, "abs_rel": abs_rel_ms},
            "real": {f: {"median_scaled": {**DEPTH, "abs_rel": v}} for f, v in real.items()},
            "tabletop": {"abs_rel": 0.2, "median_scaled": {"abs_rel": 0.1}}}


def metrics(grid_steps: int = 100) -> dict:
    return {
        "grid<b>": _depth(0.25, {"nyu": 0.30, "sun": 0.40}, "grid_lstm_depth", steps=grid_steps),
        "eigen": _depth(0.20, {"nyu": 0.31, "sun": 0.33}, "eigen"),
        "digits": {"grid_lstm_digits": {"model": "grid_lstm_digits", "acc": 0.97, "steps": 50},
                   "grid_lstm_digits_priority": {"model": "grid_lstm_digits", "acc": 0.975, "steps": 50},
                   "grid_lstm_digits_parallel": {"model": "grid_lstm_digits", "acc": 0.99, "steps": 50},
                   "lenet": {"model": "lenet", "acc": 0.98, "steps": 50}},
        "addition": {},
        "baselines": {"constant_median": {**DEPTH, "depth_m": 2.5, "median_scaled": DEPTH,
                                          "real": {"nyu": {"median_scaled": {**DEPTH, "abs_rel": 0.35}},
                                                   "sun": {"median_scaled": {**DEPTH, "abs_rel": 0.35}}}}},
    }


def test_claims_follow_the_numbers():
    c = "\n".join(report.claims(metrics()))
    assert "Grid LSTM reaches the CNN's digit accuracy: grid\\_lstm\\_digits 0.970 vs lenet 0.980 (does not hold" in c
    assert "priority dimensions add nothing (seed): grid\\_lstm\\_digits 0.970 vs grid\\_lstm\\_digits\\_priority 0.975 (holds" in c
    assert "sequential beats parallel directions (seed): grid\\_lstm\\_digits 0.970 vs grid\\_lstm\\_digits\\_parallel 0.990 (does not hold" in c
    assert "here 2.5x on the CPU" in c
    assert "0.250 vs 0.200: the CNN is better" in c
    # the Grid LSTM wins on nyu (0.30 < 0.35), loses on sun (0.40); the CNN wins on both
    assert "grid&lt;b&gt; beats the constant baseline on every real frame: does not hold (1 of 2)" in c
    assert "eigen beats the constant baseline on every real frame: holds (2 of 2)" in c
    assert "<b>" not in c


def test_section_escapes_bolds_unequal_steps_and_shows_reference_tables(tmp_path):
    ctx = SimpleNamespace(root=tmp_path, eval=tmp_path / "eval")
    md = report.section(metrics(grid_steps=200), ctx, tmp_path / "figs")
    assert "<b>" not in md and "grid&lt;b&gt;" in md
    assert "| **200** |" in md and "| **100** |" in md                  # depth runs with unequal budgets
    assert "| 50 |" in md and "**50**" not in md                         # equal digit budgets: plain
    assert "Convolutional Neural Field | 0.314 | 0.119 | 8.600 |" in md   # Make3D, from published_extra.yaml
    md_equal = report.section(metrics(), ctx, tmp_path / "figs")
    assert "**100**" not in md_equal


def test_seed_replicates_are_averaged_in_the_verdicts():
    m = metrics()
    m["eigen"]["replicate_of"] = "eigen"
    for seed, (ms, nyu) in {1: (0.10, 0.30), 2: (0.30, 0.50)}.items():   # nyu over seeds: 0.31, 0.30, 0.50
        m[f"eigen_s{seed}"] = {**_depth(ms, {"nyu": nyu, "sun": 0.33}, "eigen"), "seed": seed, "replicate_of": "eigen"}
    m["eigen"]["seed"] = 0
    rows = {(r[0], r[1]): r[2:] for r in report.seed_spread(m)}
    seeds, mean, lo, hi, const, prior = rows[("eigen", "nyu")]
    assert seeds == "0, 1, 2" and abs(mean - 0.37) < 1e-9 and (lo, hi, const, prior) == (0.30, 0.50, 0.35, None)
    assert abs(rows[("eigen", "room test")][1] - 0.20) < 1e-9       # (0.20 + 0.10 + 0.30) / 3
    assert ("grid<b>", "nyu") not in rows                            # a single run is no group
    c = "\n".join(report.claims(m))
    assert ("eigen over 3 training seeds on the real frame nyu (median-scaled AbsRel): mean 0.370 (range "
            "0.300-0.500) vs the constant baseline 0.350: does not beat it on average (2 of 3 seeds beat it)") in c
    assert "mean over 1 and 3 training seeds): 0.250 vs 0.200: the CNN is better" in c


def test_layout_prior_baseline_is_shown_and_compared():
    m = metrics()
    m["eigen"]["replicate_of"] = "eigen"
    m["eigen_s1"] = {**_depth(0.2, {"nyu": 0.29, "sun": 0.33}, "eigen"), "seed": 1, "replicate_of": "eigen"}
    m["baselines"]["layout_prior"] = {**DEPTH, "median_scaled": {**DEPTH, "abs_rel": 0.22},
                                      "real": {"nyu": {"median_scaled": {**DEPTH, "abs_rel": 0.28}},
                                               "sun": {"median_scaled": {**DEPTH, "abs_rel": 0.36}}},
                                      "tabletop": {"abs_rel": 0.3, "median_scaled": {"abs_rel": 0.15}}}
    rows = {(r[0], r[1]): r[2:] for r in report.seed_spread(m)}
    assert rows[("eigen", "nyu")][-1] == 0.28 and rows[("eigen", "room test")][-1] == 0.22
    c = "\n".join(report.claims(m))
    # eigen on nyu: mean 0.300 beats the constant 0.35, not the layout prior 0.28; on sun 0.330 beats both
    assert "vs the constant baseline 0.350: beats it on average (2 of 2 seeds beat it); the layout prior scores " \
           "0.280, which the mean does not beat" in c
    assert "the layout prior scores 0.360, which the mean beats" in c
    md = report.section(m, SimpleNamespace(root=Path("/nonexistent"), eval=Path("/nonexistent")), Path("/nonexistent"))
    assert "| layout prior | median-scaled |" in md and "| layout\\_prior | nyu |" in md
    assert "| mono: layout\\_prior | 0.300 | 0.150 |" in md


def test_flip_averaging_is_stated_per_run():
    m = metrics()
    runs = report.depth_runs(m)
    assert report.flip_note(m, runs) == " No test-time flip averaging."
    for r in runs:
        m[r]["flip_average"] = True
    assert report.flip_note(m, runs).startswith(" Every depth run predicts with flip averaging")
    m[runs[0]]["flip_average"] = False
    assert report.flip_note(m, runs).startswith(" The runs " + report.esc(runs[1]))
