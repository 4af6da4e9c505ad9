"""Which files a DVC stage reads, to check them against the stage's declared deps in dvc.yaml.

Two views of the same question, both checked by the tests against dvc.yaml:

- `imported_files(code)`: the reconbench files loaded by running `code` (a stage script's imports,
  plus the family step module the runner imports) in a fresh interpreter (tests/test_stage_deps.py);
- `record_imports(stage, log)`: what a real stage execution loaded, lazy imports included;
  `pipeline.stage` registers it at exit when `RECONBENCH_IMPORT_LOG` names a JSON-lines file (the
  end-to-end test sets it and checks every stage of the tiny pipeline).
"""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path
from typing import Any

LIB = Path(__file__).resolve().parent            # lib/reconbench


def imported_files(code: str, root: Path, env: dict[str, str] | None = None) -> list[str]:
    """Root-relative paths of the reconbench modules loaded after running `code` in a subprocess."""
    import subprocess

    probe = (code + "\nimport json, sys\nfrom pathlib import Path\n"
             "print(json.dumps(sorted(str(Path(m.__file__).resolve()) for n, m in list(sys.modules.items()) "
             "if n.startswith('reconbench') and getattr(m, '__file__', None))))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=root, env=env, capture_output=True, text=True,
                         timeout=300)
    if out.returncode != 0:
        raise RuntimeError(f"import probe failed:\n{out.stderr[-3000:]}")
    files = json.loads(out.stdout.strip().splitlines()[-1])
    return sorted(str(Path(f).relative_to(root)) for f in files if Path(f).is_relative_to(root))


def record_imports(stage: str, log_path: str | Path) -> None:
    """Append {stage, files} of the reconbench modules this process loaded (lib-relative paths)."""
    root = LIB.parent.parent
    files = sorted({str(Path(m.__file__).resolve().relative_to(root)) for name, m in list(sys.modules.items())
                    if name.startswith("reconbench") and getattr(m, "__file__", None)
                    and Path(m.__file__).resolve().is_relative_to(root)})
    with open(log_path, "a") as fh:
        fh.write(json.dumps({"stage": stage, "files": files}) + "\n")


def register_at_exit(stage: str) -> None:
    """Called by pipeline.stage: record this stage's imports at exit when RECONBENCH_IMPORT_LOG is set."""
    path = os.environ.get("RECONBENCH_IMPORT_LOG")
    if path:
        import atexit

        atexit.register(record_imports, stage, path)


def expand_stages(dvc_yaml: dict) -> dict[str, dict]:
    """dvc.yaml `stages` with `foreach` over a `vars` dict expanded: {"train@mvs": {"cmd", "deps", ...}}."""
    vars_: dict = {}
    for v in dvc_yaml.get("vars", []):
        if isinstance(v, dict):
            vars_.update(v)
    out = {}
    for name, st in dvc_yaml["stages"].items():
        if "foreach" not in st:
            out[name] = st
            continue
        ref = re.fullmatch(r"\$\{(\w+)\}", str(st["foreach"]))
        items = vars_[ref.group(1)] if ref else st["foreach"]
        if isinstance(items, list):
            items = {k: k for k in items}
        for key, item in items.items():
            def fill(s: str) -> str:
                s = s.replace("${key}", key)
                s = s.replace("${item}", key) if not isinstance(item, dict) else s
                return re.sub(r"\$\{item\.(\w+)\}", lambda m: str(item[m.group(1)]), s)

            def fill_any(x: Any) -> Any:   # a params entry: a key, or {file: [keys]}
                if isinstance(x, dict):
                    return {fill(k): [fill_any(v) for v in (vs or [])] for k, vs in x.items()}
                return fill(x)

            def paths(entries) -> list[str]:
                return [fill(e if isinstance(e, str) else next(iter(e))) for e in entries or []]

            body = st["do"]
            out[f"{name}@{key}"] = {
                "cmd": fill(body["cmd"]),
                "deps": [fill(d) for d in body.get("deps", [])],
                "params": [fill_any(p) for p in body.get("params", [])],
                **{k: paths(body.get(k)) for k in ("outs", "metrics", "plots")},
            }
    return out


def stage_outputs(dvc_yaml: dict, stage: str) -> list[str]:
    """The `outs`, `metrics` and `plots` paths of one (expanded) stage; [] for an unknown stage."""
    st = expand_stages(dvc_yaml).get(stage)
    if st is None:
        return []
    return [p if isinstance(p, str) else next(iter(p)) for k in ("outs", "metrics", "plots") for p in st.get(k) or []]


def undeclared(files: set[Path] | list[str], deps: list[str], root: Path) -> list[str]:
    """The files (absolute or root-relative) not under any declared dep path."""
    dep_paths = [(root / d).resolve() for d in deps]
    missing = []
    for f in files:
        p = (root / f).resolve() if not Path(f).is_absolute() else Path(f).resolve()
        if not any(p == d or p.is_relative_to(d) for d in dep_paths):
            missing.append(str(p.relative_to(root)) if p.is_relative_to(root) else str(p))
    return sorted(missing)
