"""Wall time of the tiny pipeline (two families) over a Prefect work pool with 1 worker against 2 workers.

Each case builds a fresh lab on 127.0.0.1 (tests/multi_cluster.py: bare git origin, directory DVC remote,
real `prefect server` and `mlflow server`), starts the workers in their own clones, and times one
`reconbench deploy --run` (deployment run until COMPLETED; server start-up not included). With one
worker it takes both work queues and runs the two family chains one after the other (one stage at a
time per clone); with two, worker-a takes `default` (pipeline + volumetric) and worker-b `gpu` (mvs).

    python benchmarks/bench_multi_workers.py [--families volumetric mvs] [--repeat 1]

Prints both times and writes benchmarks/results/multi_workers.json. The gain is bounded by the machine:
the two workers share its cores (the stages run with OMP_NUM_THREADS=1).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))   # the lab harness shared with tests/test_multi_machine_e2e.py

from multi_cluster import RECONBENCH, Cluster  # noqa: E402


def one_case(n_workers: int, families: list[str]) -> dict:
    with tempfile.TemporaryDirectory(prefix=f"bench-multi-{n_workers}-") as tmp:
        cl = Cluster(Path(tmp), families, queues={"mvs": "gpu"})
        try:
            cl.start_servers()
            if n_workers == 1:
                cl.add_worker("worker-a", ["default", "gpu"])
            else:
                cl.add_worker("worker-a", ["default"])
                cl.add_worker("worker-b", ["gpu"])
            t0 = time.perf_counter()
            proc = cl.run_ok(cl.server_root, [*RECONBENCH, "deploy", "--pool", "tiny-pool", "--run"], timeout=3600)
            wall = time.perf_counter() - t0
            assert "COMPLETED" in proc.stdout, proc.stdout[-2000:]
        finally:
            cl.close()
    return {"workers": n_workers, "wall_s": round(wall, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--families", nargs="+", default=["volumetric", "mvs"])
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    rows = []
    for rep in range(args.repeat):
        for n in (1, 2):
            row = one_case(n, args.families) | {"repeat": rep}
            print(f"{n} worker(s): tiny pipeline ({', '.join(args.families)}) in {row['wall_s']:.1f} s", flush=True)
            rows.append(row)
    out = {"families": args.families, "cpu_count": os.cpu_count(), "load_avg_1m_at_end": os.getloadavg()[0],
           "runs": rows}
    path = REPO / "benchmarks" / "results" / "multi_workers.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
