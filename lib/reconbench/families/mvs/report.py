"""The MVS section of the report: the seed's Table 1 layout on our data, the efficiency claims
tested, depth / real-scene / stereo tables, training curves, depth figures and fused clouds."""

from __future__ import annotations

import json
import logging
import math
import shutil
from pathlib import Path
from typing import Any

from reconbench.metrics.curves import settled_step
from reconbench.tables import Markup, bold_if_unequal, esc, fmt, md_table, published

log = logging.getLogger("reconbench.mvs.report")

PUBLISHED = "mvs_dtu_tanks"
LEARNED = ("mvsnet", "rmvsnet", "casmvsnet")
CURVES = Path("benchmarks") / "results" / "mvs_steps"   # written by benchmarks/bench_mvs_steps.py
MEMORY_D = Path("benchmarks") / "results" / "mvs_memory_d"   # written by benchmarks/bench_mvs_memory_d.py
# bench_mvs_steps.py --tag runs (schedules, batch sizes, option ablations) and mvs_refine_ablation.py
STUDY = Path("benchmarks") / "results" / "mvs_schedule"


def _f(x: Any, scale: float = 1.0, nd: int = 2) -> str:
    return fmt(x, scale, nd)


def published_rows(root: Path) -> list[list]:
    """Table-1 rows from the seeds' published numbers, labelled as published (DTU, GPU)."""
    ref = published(root, PUBLISHED)
    if not ref:
        return []
    names = ref["metrics"]
    rows = []
    for method, vals in ref["rows"].items():
        v = dict(zip(names, vals))
        mem = f"{v['gpu_mem_gb']} GB GPU" if v.get("gpu_mem_gb") is not None else "n/a"
        rt = f"{v['runtime_s']} (GPU)" if v.get("runtime_s") is not None else "n/a"
        rows.append([Markup(f"*published, DTU:* {esc(method)}"), "-", _f(v["dtu_acc_mm"], 1, 3),
                     _f(v["dtu_comp_mm"], 1, 3), _f(v["dtu_overall_mm"], 1, 3), "n/a", mem, rt])
    return rows


def claims(metrics: dict) -> list[str]:
    """The issue's claims, checked on these metrics; each line says holds / does not hold, with numbers."""
    by_model: dict[str, tuple[str, dict]] = {}
    for run, m in metrics.items():          # the first run of a model stands for it in the comparisons
        by_model.setdefault(m["model"], (run, m))
    out = []
    base = by_model.get("plane_sweep")
    if base:
        b = base[1].get("overall")
        for run, m in metrics.items():
            if m.get("model") in LEARNED:
                o = m.get("overall")
                if o is None or b is None:  # e.g. fusion kept no point: there is no error to compare
                    verdict = "not measured"
                else:
                    verdict = "holds" if o < b else "does not hold"
                out.append(f"- {esc(run)} beats the plane-sweep baseline in overall error: **{verdict}** "
                           f"({_f(o, 1000)} mm vs {_f(b, 1000)} mm).")

    def cmp(a: str, b: str, key: str, less: bool) -> str | None:
        if a not in by_model or b not in by_model:
            return None
        x, y = by_model[a][1].get(key), by_model[b][1].get(key)
        if x is None or y is None:
            return None
        if x == y:  # e.g. both forward-pass peaks below the process's import high-water mark
            return f"**not resolved** (equal: {_f(x, 1, 3)} vs {_f(y, 1, 3)}; measure at a larger resolution or D)"
        ok = x < y if less else x > y
        return f"**{'holds' if ok else 'does not hold'}** ({_f(x, 1, 3)} vs {_f(y, 1, 3)})"

    for a, b, key, less, text in [
        ("casmvsnet", "mvsnet", "peak_mem_mb", True, "CasMVSNet uses less peak memory (MB) than MVSNet"),
        ("casmvsnet", "mvsnet", "forward_mem_mb", True, "CasMVSNet's forward pass adds less memory (MB) than MVSNet's"),
        ("casmvsnet", "mvsnet", "sec_per_view", True, "CasMVSNet is faster (s per depth map) than MVSNet"),
        ("rmvsnet", "mvsnet", "peak_mem_mb", True, "R-MVSNet uses less peak memory (MB) than MVSNet"),
        ("rmvsnet", "mvsnet", "forward_mem_mb", True, "R-MVSNet's forward pass adds less memory (MB) than MVSNet's"),
        ("rmvsnet", "mvsnet", "sec_per_view", False, "R-MVSNet is slower (s per depth map) than MVSNet"),
    ]:
        r = cmp(a, b, key, less)
        if r:
            out.append(f"- {text}: {r}.")
    out += seed_accuracy_claims(metrics)
    full = by_model.get("mvsnet", (None, {}))[1].get("full_res_bench")
    if full and "casmvsnet" in by_model:
        cas = by_model["casmvsnet"][1]
        for key, text in (("peak_mem_mb", "peak memory (MB)"), ("forward_mem_mb", "forward-pass memory (MB)"),
                          ("sec_per_view", "time (s per depth map)")):
            x, y = cas.get(key), full.get(key)
            if x is not None and y is not None:
                out.append(f"- At equal final resolution (MVSNet with its cost volume at full resolution, as "
                           f"CasMVSNet's last stage; same D, benchmark only): CasMVSNet uses less {text}: "
                           f"**{'holds' if x < y else 'does not hold'}** ({_f(x, 1, 3)} vs {_f(y, 1, 3)}).")
    return out


ABLATED = ("refine", "label")   # the seed's ablations: refinement, and the cross-entropy label


def seed_accuracy_claims(metrics: dict) -> list[str]:
    """Seed 002's accuracy claims on these metrics: coarse-to-fine (CasMVSNet) beats recurrent (R-MVSNet)
    in overall error; learned MVS wins "particularly" on completeness (its relative gain over the plane
    sweep larger in completeness than in accuracy); and the refinement / label ablations, wherever two runs
    of one model differ in that option alone (otherwise the line says the profile has no such pair)."""
    def num(m: dict, k: str) -> float | None:
        v = m.get(k)
        return v if isinstance(v, (int, float)) and math.isfinite(v) else None

    out = []
    cas = [(r, m) for r, m in metrics.items() if m.get("model") == "casmvsnet" and num(m, "overall") is not None]
    rec = [(r, m) for r, m in metrics.items() if m.get("model") == "rmvsnet" and num(m, "overall") is not None]
    for cr, c in cas[:1]:
        for rr, r in rec:
            ok = c["overall"] < r["overall"]
            out.append(f"- Coarse-to-fine beats recurrent on DTU-like data (seed): {esc(cr)} vs {esc(rr)} overall "
                       f"**{'holds' if ok else 'does not hold'}** ({_f(c['overall'], 1000)} vs "
                       f"{_f(r['overall'], 1000)} mm).")
    base = next((m for m in metrics.values() if m.get("model") == "plane_sweep"), None)
    if base and num(base, "acc") and num(base, "comp"):
        for run, m in metrics.items():
            if m.get("model") not in LEARNED or num(m, "acc") is None or num(m, "comp") is None:
                continue
            ga, gc = 1 - m["acc"] / base["acc"], 1 - m["comp"] / base["comp"]
            out.append(f"- Learned MVS wins particularly on completeness (seed): {esc(run)} "
                       f"**{'holds' if gc > ga and gc > 0 else 'does not hold'}** (gain over the plane sweep: "
                       f"completeness {gc:+.1%}, accuracy {ga:+.1%}).")
    for key in ABLATED:
        pairs = []
        runs = [(r, m) for r, m in metrics.items() if m.get("model") in LEARNED and num(m, "overall") is not None]
        for i, (ra, a) in enumerate(runs):
            for rb, b in runs[i + 1:]:
                oa, ob = a.get("options") or {}, b.get("options") or {}
                diff = {k for k in set(oa) | set(ob) if oa.get(k) != ob.get(k)}
                if a["model"] == b["model"] and diff == {key}:
                    pairs.append((ra, a, rb, b))
        for ra, a, rb, b in pairs:
            out.append(f"- Ablation of `{key}` ({a['model']}): {esc(ra)} ({esc(a['options'][key])}) "
                       f"{_f(a['overall'], 1000)} mm vs {esc(rb)} ({esc(b['options'][key])}) {_f(b['overall'], 1000)} mm overall.")
        if not pairs:
            out.append(f"- Ablation of `{key}` (seed): **not measured** in this profile (no two runs of one model "
                       f"differ in `{key}` alone).")
    return out


def cut_table(metrics: dict, runs: list[str], steps: dict) -> list[str]:
    """Overall error (and completeness) of every run at each outlier cut of `eval.cut_sensitivity`: how much
    of a margin is the choice of cut (a cut of a few pixel footprints hides every larger hole)."""
    cuts = sorted({c for m in metrics.values() for c in (m.get("by_cut") or {})}, key=lambda c: float(c[:-2]))
    if not cuts:
        return []
    base = next((metrics[r] for r in runs if metrics[r].get("model") == "plane_sweep"), None)
    rows = []
    for r in runs:
        bc = metrics[r].get("by_cut") or {}
        cells = []
        for c in cuts:
            o, b = (bc.get(c) or {}).get("overall"), ((base or {}).get("by_cut") or {}).get(c, {}).get("overall")
            rel = f" ({o / b - 1:+.1%})" if o is not None and b and math.isfinite(o) and r != "plane_sweep" else ""
            cells += [_f((bc.get(c) or {}).get("comp"), 1000), Markup(f"{_f(o, 1000)}{esc(rel)}")]
        rows.append([r, steps.get(r, "-"), *cells])
    head = [h for c in cuts for h in (f"Comp. @{c} cut", f"Overall @{c} cut (vs plane sweep)")]
    return ["", "### Completeness and overall error against the outlier cut (mm)", "",
            "DTU excludes distances at or beyond a cut (20 mm, ~100 pixel footprints at its 1600 x 1200 px) from "
            "accuracy and completeness. At this profile's resolution a pixel footprint is ~5 mm, so the cut decides "
            "whether holes in a fused cloud count: the headline numbers above use `eval.outlier_cut`; the same "
            "clouds at the other cuts:", "", *md_table(["Method", "steps", *head], rows)]


PAPER_LR = 1e-3   # MVSNet and R-MVSNet (RMSProp) and CasMVSNet (Adam) all train at this learning rate


def departures(metrics: dict, lrs: dict[str, float] | None = None) -> list[str]:
    """Every remaining departure from the papers, per run, from its options (as evaluated), its learning
    rate (`lrs`: run -> lr, as evaluate@mvs recorded it) and the shared setting. A run's line names only what its options
    still change."""
    out = ["- All models: trained on procedural tabletops at the profile's `mvs.data` size (default 96 x 128 px, 2 "
           "source views; papers: DTU at 640 x 512, 2-4 source views), a few hundred to 2,500 steps of Adam with a cosine schedule on the CPU "
           "(papers: ~100k steps, RMSProp / Adam on GPUs); group norm instead of batch norm; our depth-"
           "consistency fusion (fusion.py) instead of fusibile / the authors' filters.",
           "- 3D U-Nets (MVSNet, CasMVSNet): the decoder upsamples trilinearly and convolves instead of "
           "transposed 3D convolutions."]
    for run, m in metrics.items():
        o, model = m.get("options") or {}, m.get("model")
        d: list[str] = []
        if model == "mvsnet":
            if o.get("feat_out") != 32 or o.get("refine_channels") != 32:
                d.append(f"feature / refinement channels {o.get('feat_out')} / {o.get('refine_channels')} (paper 32 / 32)")
            if o.get("num_depth") != 192:
                d.append(f"D = {o.get('num_depth')} (paper 192)")
            if o.get("refine") and o.get("refine_resolution") == "full":
                d.append("refinement on the upsampled full-resolution depth (paper: at 1/4)")
        elif model == "rmvsnet":
            if o.get("features") != "unet":
                d.append("MVSNet's feature tower (paper: a 2D U-Net)")
            if not o.get("pre_conv"):
                d.append("no 2D conv before the GRUs")
            if not o.get("negate_cost"):
                d.append("the cost not negated")
            if o.get("label") != "nearest":
                d.append("two-hot cross-entropy target (paper: one-hot)")
            if o.get("subhypothesis_window"):
                d.append(f"sub-hypothesis expectation over +-{o.get('subhypothesis_window')} (paper: plain WTA)")
            if o.get("refine") != "variational":
                d.append(f"refinement {o.get('refine')} (paper: variational)")
            else:
                d.append(f"variational refinement simplified: {o.get('variational_iters')} Adam steps on the "
                         f"full-resolution depth map, 3x3 ZNCC to each source + bilateral smoothness")
            if o.get("feat_out") != 32:
                d.append(f"{o.get('feat_out')} feature channels (paper 32)")
            d.append(f"D = {o.get('num_depth')}, hypotheses uniform in {o.get('sampling', 'depth').replace('_', ' ')} "
                     f"(paper: D = 256 on DTU, inverse depth on deep scenes)")
        elif model == "casmvsnet":
            if (o.get("hypotheses"), o.get("interval_ratios")) != ([48, 32, 8], [4.0, 2.0, 1.0]):
                d.append(f"hypotheses {o.get('hypotheses')} at interval ratios {o.get('interval_ratios')} "
                         f"(paper 48/32/8 at 4/2/1)")
            if o.get("loss_resolution") != "stage":
                d.append("stage losses on depths upsampled to full resolution (paper: at each stage's resolution)")
        lr = (lrs or {}).get(run)
        if model != "plane_sweep" and lr is not None and not math.isclose(lr, PAPER_LR):
            d.append(f"learning rate {lr:g} (paper {PAPER_LR:g}; chosen for this budget by the schedule study below)")
        if d:
            out.append(f"- {esc(run)} ({esc(model)}): " + "; ".join(d) + ".")
    return out


def crossings(metrics: dict) -> list[str]:
    """Per learned run: the first validation step whose MAE is below the plane sweep's on the same views."""
    base = next((m["val"]["mae"] for m in metrics.values() if m.get("model") == "plane_sweep"
                 and (m.get("val") or {}).get("mae") is not None), None)
    if base is None:
        return []
    out = []
    for r, m in metrics.items():
        hist = (m.get("train") or {}).get("val_history") or []
        if not hist:
            continue
        first = next((h["step"] for h in hist if h.get("mae") is not None and h["mae"] < base), None)
        last = hist[-1].get("mae")
        out.append(f"- {esc(r)}: validation MAE {_f(last, 1000)} mm after {hist[-1]['step']} steps vs plane sweep "
                   f"{_f(base, 1000)} mm; " + (f"below the baseline from step {first} on (first validation below it)."
                                               if first is not None else "never below the baseline within the budget."))
    return out


def training_figure(metrics: dict, path: Path) -> bool:
    """Validation MAE against training steps per learned run, the plane sweep's test MAE as a line."""
    runs = {r: m["train"]["val_history"] for r, m in metrics.items() if m.get("train", {}).get("val_history")}
    if not runs:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for r, hist in runs.items():
        ax.plot([h["step"] for h in hist], [h.get("mae", float("nan")) * 1000 for h in hist], marker="o", label=r)
    for r, m in metrics.items():
        if m.get("model") == "plane_sweep" and (m.get("val") or {}).get("mae") is not None:
            ax.axhline(m["val"]["mae"] * 1000, color="k", ls="--", label=f"{r} (same validation views)")
    ax.set_xlabel("training step")
    ax.set_ylabel("validation depth MAE (mm)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def load_curves(root: Path) -> dict[str, dict]:
    """The long test-error-vs-steps measurements ({run: record}, see curve.measure); {} if none."""
    out = {}
    for p in sorted((Path(root) / CURVES).glob("*.json")):
        try:
            rec = json.loads(p.read_text())
            out[rec["run"]] = rec
        except (OSError, ValueError, KeyError) as e:
            log.warning("%s: unreadable training-budget curve (%s); rerun benchmarks/bench_mvs_steps.py", p, e)
    return out


def memory_d_lines(root: Path) -> list[str]:
    """Seed 002's claim "recurrent regularisation scales better with D", from the memory-vs-D benchmark
    results (one table per measured resolution and a verdict line each); [] if none was measured."""
    out = []
    for p in sorted((Path(root) / MEMORY_D).glob("*.json")):
        try:
            rec = json.loads(p.read_text())
            rows = rec["rows"]
        except (OSError, ValueError, KeyError) as e:
            log.warning("%s: unreadable memory-vs-D result (%s); rerun benchmarks/bench_mvs_memory_d.py", p, e)
            continue
        depths = sorted({r["D"] for r in rows})
        models = list(dict.fromkeys(r["model"] for r in rows))
        mem = {(r["model"], r["D"]): r["forward_mem_mb"] for r in rows}
        out += ["", f"{rec['height']} x {rec['width']} px, V = {rec['views']}, {rec['threads']} thread(s): memory the "
                    "forward pass adds (MB) against D", ""]
        out += md_table(["Model", *(f"D = {d}" for d in depths), "growth"],
                        [[m, *(_f(mem.get((m, d)), 1, 1) for d in depths),
                          f"x{mem[(m, depths[-1])] / mem[(m, depths[0])]:.2f}"
                          if mem.get((m, depths[0])) and mem.get((m, depths[-1])) is not None else "n/a"]
                         for m in models])
        g = {m: mem[(m, depths[-1])] / mem[(m, depths[0])] for m in ("mvsnet", "rmvsnet")
             if mem.get((m, depths[0])) and mem.get((m, depths[-1])) is not None}
        if len(g) == 2:
            out += ["", f"- R-MVSNet's memory grows less with D than MVSNet's (D = {depths[0]} -> {depths[-1]}): "
                        f"**{'holds' if g['rmvsnet'] < g['mvsnet'] else 'does not hold'}** "
                        f"(x{g['rmvsnet']:.2f} vs x{g['mvsnet']:.2f})."]
    return out


def _final(rec: dict, key: str = "overall") -> float | None:
    pts = [q for q in rec.get("points", []) if q.get(key) is not None]
    return pts[-1][key] if pts else None


def study_lines(root: Path) -> list[str]:
    """The schedule study and the ablations (issue 12, item 2), from `benchmarks/results/mvs_schedule/`: one
    table of the tagged training runs (each row's steps, batch, lr and schedule, and the test error at its
    last step beside the plane sweep on the same scenes) and one of the refinement ablation, with a verdict
    line each; [] if nothing was measured."""
    folder = Path(root) / STUDY
    recs, refine = {}, None
    for p in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            rec = json.loads(p.read_text())
        except (OSError, ValueError) as e:
            log.warning("%s: unreadable study result (%s); rerun the benchmark that wrote it", p, e)
            continue
        if p.stem == "refine_ablation":
            refine = rec
        elif rec.get("points"):
            recs[p.stem] = rec
    out = schedule_lines(recs) if recs else []
    return out + (refine_lines(refine["runs"]) if refine and refine.get("runs") else [])


def schedule_lines(recs: dict[str, dict]) -> list[str]:
    """The tagged bench_mvs_steps runs ({name: record}): their table, per model a verdict per sample budget
    on the runs without changed options, and per option ablation a verdict against its otherwise equal run."""
    final = {n: _final(r) for n, r in recs.items()}
    samples = {n: r["steps"] * r["batch_size"] for n, r in recs.items()}
    rows = [[n, r["run"], r["steps"], r["batch_size"], samples[n], f"{r['lr']:g}", r["lr_schedule"],
             ", ".join(f"{k}={v}" for k, v in (r.get("options_changed") or {}).items()) or "-",
             _f(final[n], 1000), _f(_final(r, "mae"), 1000), _f(r["baseline"]["overall"], 1000)]
            for n, r in recs.items()]
    equal = len(set(samples.values())) == 1
    out = ["", "Training runs of `benchmarks/bench_mvs_steps.py --tag` (one CPU thread each, the default "
               "profile's data; samples = steps x batch, "
           + ("equal in every row):" if equal else "**not equal across rows**: compare with care):"), ""]
    out += md_table(["Study run", "model", "steps", "batch", "samples", "lr", "schedule", "options changed",
                     "Overall (mm)", "depth MAE (mm)", "plane sweep (mm)"], rows)
    setting = lambda r: (r["lr"], r["lr_schedule"], r["batch_size"], r["steps"])   # noqa: E731
    for run in dict.fromkeys(r["run"] for r in recs.values()):
        group = {n: r for n, r in recs.items() if r["run"] == run}
        plain = {n: r for n, r in group.items() if not r.get("options_changed") and final[n] is not None}
        out += [""]
        for budget in sorted({samples[n] for n in plain}):
            scored = {n: final[n] for n in plain if samples[n] == budget}
            best = min(scored, key=scored.get)
            base = group[best]["baseline"]["overall"]
            what = (f"best {esc(best)} at {scored[best] * 1000:.2f} mm (range {min(scored.values()) * 1000:.2f}-"
                    f"{max(scored.values()) * 1000:.2f} mm over {len(scored)} settings)" if len(scored) > 1
                    else f"{esc(best)} at {scored[best] * 1000:.2f} mm")
            out += [f"- Schedule and batch size ({esc(run)}, {budget} training samples): {what}; below the plane "
                    f"sweep's {base * 1000:.2f} mm: **{'holds' if scored[best] < base else 'does not hold'}**."]
        for n, r in group.items():
            ch = r.get("options_changed") or {}
            twin = next((m for m, q in plain.items() if setting(q) == setting(r)), None)
            if ch and twin and final[n] is not None:
                a, b = final[twin], final[n]
                what = ", ".join(f"{k}={v}" for k, v in ch.items())
                out += [f"- Ablation ({esc(run)}): {esc(what)} instead of the run's own option: overall "
                        f"{b * 1000:.2f} vs {a * 1000:.2f} mm ({esc(twin)}): the run's own setting is "
                        f"**{'better' if a < b else 'not better'}**."]
    return out


def refine_lines(runs: dict[str, dict]) -> list[str]:
    """The refinement ablation (benchmarks/mvs_refine_ablation.py `runs`): its table and a verdict per run."""
    rows, verdicts = [], []
    for run, r in runs.items():
        w, wo = r["with"]["overall"], r["without"]["overall"]
        refine = {True: "learned", False: "none"}.get(r["refine"], r["refine"])   # MVSNet's option is a bool
        rows.append([run, r.get("steps"), str(refine), "exact" if r.get("exact") else "approximate",
                     _f(w, 1000), _f(wo, 1000), _f(r["with"].get("mae"), 1000), _f(r["without"].get("mae"), 1000)])
        verdicts.append(f"- Refinement helps {esc(run)} ({refine}): **{'holds' if w < wo else 'does not hold'}** "
                        f"(overall {w * 1000:.2f} with vs {wo * 1000:.2f} mm without).")
    out = ["", "Refinement ablation (`benchmarks/mvs_refine_ablation.py`): the pipeline's trained weights scored "
               "with and without their refinement. Exact where the backbone trains the same without it (R-MVSNet's "
               "refinement net learns from a detached input; the paper's variational refinement runs at test time "
               "only); approximate for MVSNet, whose refinement loss reaches the backbone.", ""]
    out += md_table(["Run", "steps", "refinement", "ablation", "Overall with (mm)", "Overall without (mm)",
                     "MAE with (mm)", "MAE without (mm)"], rows)
    return out + ["", *verdicts]


def run_settings(metrics: dict, key: str) -> dict:
    """{run: value} of a per-run setting evaluate@mvs recorded (`lr`, `curve_hash`), for the runs that have it."""
    return {r: m[key] for r, m in metrics.items() if m.get(key) is not None}


def budget_figure(curves: dict[str, dict], metrics: dict, path: Path) -> None:
    """Test overall error against training steps (long runs), the plane sweep as a dashed line, and
    each default-profile run's own result as a star at its step budget."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    colors = {}
    for r, rec in curves.items():
        pts = rec["points"]
        line, = ax.plot([p["step"] for p in pts], [p["overall"] * 1000 for p in pts], marker=".", label=f"{r} (long run)")
        colors[r] = line.get_color()
        if rec.get("crossing_step"):
            ax.axvline(rec["crossing_step"], color=line.get_color(), ls=":", lw=1)
    base = next(iter(curves.values()))["baseline"]["overall"] * 1000
    ax.axhline(base, color="k", ls="--", label="plane sweep (same scenes)")
    for r, m in metrics.items():
        steps = (m.get("train") or {}).get("steps")
        if steps and m.get("overall") is not None and math.isfinite(m["overall"]):
            ax.plot([steps], [m["overall"] * 1000], marker="*", ms=12, color=colors.get(r, "gray"), ls="none",
                    label=f"{r}: this run ({steps} steps)")
    ax.set_xlabel("training step")
    ax.set_ylabel("test overall error (mm)")
    lo = min(base, *(p["overall"] * 1000 for rec in curves.values() for p in rec["points"]))
    ax.set_ylim(lo * 0.9, base * 2.2)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def budget_lines(curves: dict[str, dict], metrics: dict, hashes: dict[str, str]) -> list[str]:
    """One line per measured run: where its long run crosses the plane sweep, what that costs at this
    run's measured seconds per step, and whether the curve was measured with the current settings."""
    out = []
    for r, rec in curves.items():
        base = rec["baseline"]["overall"]
        pts = rec["points"]
        best = min(pts, key=lambda p: p["overall"]) if pts else None
        train = (metrics.get(r) or {}).get("train") or {}
        sps = train["seconds"] / train["steps"] if train.get("seconds") and train.get("steps") else rec.get("sec_per_step")
        if rec.get("crossing_step"):
            c = rec["crossing_step"]
            prev = max([p["step"] for p in pts if p["step"] < c], default=0)
            cost = f", about {c * sps / 60:.0f} min of training at this run's {sps:.2f} s/step" if sps else ""
            text = (f"crosses the plane sweep ({_f(base, 1000)} mm) between steps {prev} and {c} "
                    f"({_f(next(p['overall'] for p in pts if p['step'] == c), 1000)} mm at {c}){cost}")
            settled = settled_step(pts, base)
            if settled != c:
                text += (f"; stays below it from step {settled} on" if settled else
                         f"; but its last point ({_f(pts[-1]['overall'], 1000)} mm at {pts[-1]['step']}) is above it")
        else:
            text = (f"does not cross the plane sweep ({_f(base, 1000)} mm) within {rec['steps']} steps "
                    f"(best {_f(best['overall'] if best else None, 1000)} mm at step {best['step'] if best else 'n/a'})")
        here = metrics.get(r, {})
        mine = (f"; this run: {train.get('steps')} steps, {_f(here.get('overall'), 1000)} mm"
                if here.get("overall") is not None else "")
        stale = ("" if hashes.get(r) in (None, rec.get("config_hash")) else
                 " **Measured with other data/model settings than this profile's: rerun the benchmark.**")
        out.append(f"- {esc(r)}: {text}{mine}.{stale}")
    return out


def section(metrics: dict, ctx, fig_dir: Path) -> str:
    """Markdown of the MVS section; copies the evaluate stage's figures into `fig_dir` (reports/figures/mvs)."""
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    src = Path(ctx.eval) / "figures"
    figs = sorted(src.glob("*.png")) if src.is_dir() else []
    for p in figs:
        shutil.copy2(p, fig_dir / p.name)
    rel = f"figures/{fig_dir.name}"
    order = {"plane_sweep": 0, **{m: i + 1 for i, m in enumerate(LEARNED)}}
    runs = sorted(metrics, key=lambda r: (order.get(metrics[r].get("model"), 99), r))  # baseline first
    lines = ["## Multi-view stereo (seed 002)", "",
             "Synthetic tabletop test scenes (scene units metres; numbers in mm). Accuracy / completeness / overall "
             "by DTU's procedure (jzhangbs/DTUeval-python: the fused cloud thinned greedily by radius, the "
             "ground truth as is, distances at or beyond the outlier cut `eval.outlier_cut` excluded) against ground-truth mesh points seen by at least one view; F-score at the eval tau. "
             "Peak memory is the benchmark process's resident-set high-water mark on the CPU (not GPU memory); "
             "run time is seconds per depth map on the CPU at the benchmark resolution. Published rows are DTU "
             "numbers on GPUs from the seed's Table 1: context, not comparable values. Steps: each learned run's "
             "training steps (bold: the runs here had different budgets, sized by their CPU cost; the training-budget "
             "curves below show each model's error against steps).", ""]
    steps = bold_if_unequal({r: (metrics[r].get("train") or {}).get("steps") for r in runs
                             if metrics[r].get("model") != "plane_sweep"})
    table1 = []
    for r in runs:
        m = metrics[r]
        mem = f"{_f(m.get('peak_mem_mb'), 1, 0)} MB RSS" if m.get("peak_mem_mb") is not None else "n/a"
        table1.append([Markup(f"**{esc(r)}**"), steps.get(r, "-"), _f(m.get("acc"), 1000), _f(m.get("comp"), 1000),
                       _f(m.get("overall"), 1000), _f(m.get("fscore"), 1, 3), mem, _f(m.get("sec_per_view"), 1, 3)])
    lines += md_table(["Method", "steps", "Acc. (mm)", "Comp. (mm)", "Overall (mm)", "F-score", "Peak memory",
                       "Run-time (s)"], table1 + published_rows(Path(ctx.root)))
    bench = next((m.get("bench") for m in metrics.values() if m.get("bench")), None)
    if bench:
        lines += ["", f"Benchmark: {bench['height']}x{bench['width']} pixels, {bench['views']} views, "
                      f"{bench['threads']} CPU thread(s), a fresh process per model."]
    lines += cut_table(metrics, runs, steps)
    c = claims(metrics)
    if c:
        lines += ["", "### Claims tested on our runs", "", *c]
    lines += ["", "### Departures from the papers", "", *departures(metrics, run_settings(metrics, "lr"))]
    # depth-map metrics
    thr = sorted({k for m in metrics.values() for k in m if k.startswith("within_")}, key=lambda k: float(k[7:-2]))
    lines += ["", "### Depth maps (synthetic test views)", ""]
    depth_rows = []
    for r in runs:
        m = metrics[r]
        kept = [s.get("kept_share") for s in m.get("scenes", {}).values() if s.get("kept_share") is not None]
        depth_rows.append([r, steps.get(r, "-"), _f(m.get("abs_rel"), 1, 4), _f(m.get("mae"), 1000),
                           *(_f(m.get(k), 1, 3) for k in thr), _f(sum(kept) / len(kept) if kept else None, 1, 3)])
    lines += md_table(["Method", "steps", "AbsRel", "MAE (mm)", *(f"share {k[7:]}" for k in thr), "fused points kept"],
                      depth_rows)
    # real scenes and stereo
    real = sorted({s for m in metrics.values() for s, v in m.get("scenes", {}).items() if "pixel_footprint_m" in v})
    if real:
        lines += ["", "### Real scenes (ground-truth cameras; no ground-truth geometry)", "",
                  "Against points triangulated from the ground-truth cameras (SIFT matches, DLT, reprojection error "
                  "< 1 px): acc = fused -> triangulated, comp = triangulated -> fused, F-score at 2 pixel footprints; "
                  "thinning radius 1 and outlier cut 10 pixel footprints of the scene.", ""]
        lines += md_table(["Method", "steps", "scene", "acc (mm)", "comp (mm)", "F-score", "fused points",
                           "footprint (mm/px)"],
                          [[r, steps.get(r, "-"), sc, _f(v.get("acc"), 1000), _f(v.get("comp"), 1000),
                            _f(v.get("fscore"), 1, 3), v.get("points"), _f(v.get("pixel_footprint_m"), 1000)]
                           for r in runs for sc in real if (v := metrics[r].get("scenes", {}).get(sc))])
    stereo = sorted({s for m in metrics.values() for s, v in m.get("scenes", {}).items() if "epe" in v})
    if stereo:
        lines += ["", "### Rectified stereo pair (two-view sample, scored in disparity, original pixels)", ""]
        lines += md_table(["Method", "steps", "scene", "EPE (px)", "bad > 1 px", "bad > 2 px", "bad > 4 px"],
                          [[r, steps.get(r, "-"), sc, _f(v.get("epe")), _f(v.get("bad_1"), 1, 3),
                            _f(v.get("bad_2"), 1, 3), _f(v.get("bad_4"), 1, 3)]
                           for r in runs for sc in stereo if (v := metrics[r]["scenes"].get(sc))])
    if training_figure(metrics, fig_dir / "training_curves.png"):
        lines += ["", "### Training", "", "Validation depth MAE against training steps; the dashed line is the "
                  "plane sweep's MAE on the same validation views.", "", *crossings(metrics), "",
                  f"![training curves]({rel}/training_curves.png)"]
    curves = load_curves(Path(ctx.root))
    if curves:
        budget_figure(curves, metrics, fig_dir / "budget_curves.png")
        how = "; ".join(f"{r}: {c['steps']} steps, scored every {c['every']}, lr {c['lr']:g} ({c['lr_schedule']}), "
                        f"batch {c['batch_size']}, {c['threads']} thread(s)" for r, c in curves.items())
        lines += ["", "### Training budget: test overall error against steps", "",
                  "This run trains each learned model for its `train.steps` (stars: its own results). How the test "
                  "error falls with more training was measured once, longer (`benchmarks/bench_mvs_steps.py`): each "
                  "learned model trained alone through the shared loop, the synthetic test scenes fused and scored "
                  f"with this section's fusion and metrics ({how}).", "",
                  *budget_lines(curves, metrics, run_settings(metrics, "curve_hash")), "",
                  f"![training budget]({rel}/budget_curves.png)"]
    study = study_lines(Path(ctx.root))
    if study:
        lines += ["", "### Training schedule and ablations", *study]
    mem_d = memory_d_lines(Path(ctx.root))
    if mem_d:
        lines += ["", "### Memory against the number of hypotheses D", "",
                  "Measured once by `benchmarks/bench_mvs_memory_d.py` (a fresh process per model and D, freshly "
                  "initialised weights; CasMVSNet at the same finest interval with [D/4, D/8, D/16] hypotheses at "
                  "ratios 4/2/1).", *mem_d]
    depth_figs = [p.name for p in figs if p.name.startswith("depth_")]
    if depth_figs:
        lines += ["", "### Depth maps", "", "Reference image, ground-truth depth, predicted depth, absolute error "
                  "(0-2 cm) and confidence, one row per model.", ""]
        lines += [f"![{n}]({rel}/{n})" for n in depth_figs]
    names = {p.name for p in figs}
    scenes = sorted({s for m in metrics.values() for s in m.get("scenes", {})})
    fused_rows = []
    for sc in scenes:
        cells = [Markup(f"![{esc(r)} {esc(sc)}]({rel}/fused_{r}_{sc}.png)") if f"fused_{r}_{sc}.png" in names
                 else "n/a" for r in runs]
        if any(c != "n/a" for c in cells):
            fused_rows.append([sc, *cells])
    if fused_rows:
        lines += ["", "### Fused point clouds", "", "Each model's fused cloud splatted into a middle view of the scene "
                  "(white = no point).", "", *md_table(["scene", *runs], fused_rows)]
    return "\n".join(lines) + "\n"
