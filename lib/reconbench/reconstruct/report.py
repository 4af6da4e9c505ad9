"""The report's "Your captures" section: one line per reconstructed source (data/reconstructions/*/manifest.json)."""

from __future__ import annotations

import json
from pathlib import Path

from reconbench.reconstruct.run import MANIFEST, summary_line
from reconbench.tables import esc

# the two kinds of novel views a posed scene gets: (folder / MP4 stem, label)
VIEW_KINDS = (("novel_views", "novel views"), ("splat_views", "splat-family novel views"))


def section(recon_root: Path, fig_dir: Path | None = None) -> str | None:
    """Markdown: per source, what it produced (fused points, mesh, scale) and what is missing and why;
    None when nothing was reconstructed. With `fig_dir` (reports/figures/scenes), each scene with points or a
    mesh also gets an interactive offline 3D page there (reconstruct.view), linked from its line, and each scene
    with novel views (of the fused-cloud Gaussians; from the splat family's model) gets each MP4 copied there
    (linked) and a strip of three of its frames (shown under the line), with the splat family's held-out scores."""
    manifests = sorted(Path(recon_root).glob(f"*/{MANIFEST}"))
    if not manifests:
        return None
    lines = ["## Your captures", "",
             "Per capture source (`reconstruct@<source>`; files and units in data/reconstructions/<source>/"
             "manifest.json; `reconbench export SCENE --format colmap|nerfstudio|ply|splat DIR`):", ""]
    for p in manifests:
        m = json.loads(p.read_text())
        links, shows = [], []
        if fig_dir is not None:
            from reconbench.reconstruct.view import scene_page

            for name, sc in m.get("scenes", {}).items():
                try:
                    if scene_page(p.parent / sc.get("folder", ""), Path(fig_dir) / f"{name}.html", name):
                        links.append(f"[3D view of {esc(name)}](figures/{Path(fig_dir).name}/{esc(name)}.html)")
                except Exception as e:   # a page that cannot be drawn must not stop the report
                    links.append(f"(no 3D view of {esc(name)}: {esc(type(e).__name__)})")
                for stem, label in VIEW_KINDS:
                    try:
                        if novel_views(p.parent / sc.get("folder", ""), Path(fig_dir), name, stem=stem):
                            rel = f"figures/{Path(fig_dir).name}/{esc(name)}_{stem}"
                            links.append(f"[{label} of {esc(name)} (MP4)]({rel}.mp4)")
                            shows.append(f"  ![{label} of {esc(name)}]({rel}.png)")
                    except Exception as e:
                        links.append(f"(no {label} of {esc(name)}: {esc(type(e).__name__)})")
                held = (sc.get("splat_family") or {}).get("held_out")
                if held:
                    f = sc["splat_family"]
                    shows.append(f"  splat family ({esc(f['run'])}), input views re-rendered from their "
                                 f"{f['context_views']} nearest others at {f['model_input_size']} px: PSNR "
                                 f"{held['psnr']:.2f} dB, SSIM {held['ssim']:.3f} (flat mean colour "
                                 f"{held['mean_colour_psnr']:.2f} dB) over {len(held['views'])} views")
        lines.append(f"- {esc(summary_line(m))}" + (" — " + ", ".join(links) if links else ""))
        lines += shows
    return "\n".join(lines) + "\n"


def novel_views(rec_dir: Path, fig_dir: Path, name: str, n_show: int = 3, stem: str = "novel_views") -> bool:
    """Copy `rec_dir`/<stem>.mp4 to `fig_dir`/<name>_<stem>.mp4 and write <name>_<stem>.png, `n_show` frames
    of `rec_dir`/<stem>/ spread along the path side by side; False (nothing written) without those views."""
    import shutil

    import numpy as np
    from PIL import Image

    mp4, frames = Path(rec_dir) / f"{stem}.mp4", sorted((Path(rec_dir) / stem).glob("*.png"))
    if not mp4.is_file() or not frames:
        return False
    fig_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy2(mp4, fig_dir / f"{name}_{stem}.mp4")
    pick = sorted({round(i) for i in np.linspace(0, len(frames) - 1, min(n_show, len(frames)))})
    ims = [np.asarray(Image.open(frames[i]).convert("RGB")) for i in pick]
    h = min(im.shape[0] for im in ims)
    Image.fromarray(np.concatenate([im[:h] for im in ims], 1)).save(fig_dir / f"{name}_{stem}.png")
    return True
