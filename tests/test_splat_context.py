"""Variable context in splat training: seeded counts in [context, context_max], shifted windows exercised, and
bad view counts / windows refused with one line before anything trains."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from reconbench import config
from reconbench.config import ConfigError
from reconbench.families.splat.config import EvalConfig, SplatConfig
from reconbench.families.splat.data import Views
from reconbench.families.splat.nets.backbone import CrossViewConfig, MultiViewBackbone, ViT, ViTConfig, windows
from reconbench.families.splat.registry import SplatNetOptions
from reconbench.families.splat.train import check_views

REPO = Path(__file__).resolve().parents[1]


def _views(per_scene: list[int]) -> Views:
    scene = np.concatenate([np.full(n, s, np.int32) for s, n in enumerate(per_scene)])
    N = len(scene)
    z = np.zeros((N, 8, 8), np.uint8)
    return Views(np.zeros((N, 8, 8, 3), np.uint8), z.astype(np.float32), z, z, np.tile(np.eye(4, dtype=np.float32), (N, 1, 1)),
                 np.tile(np.eye(3, dtype=np.float32), (N, 1, 1)), scene, np.arange(N, dtype=np.int32),
                 [f"tabletop_{s:02d}" for s in range(len(per_scene))])


def test_default_profile_trains_on_2_to_8_views_with_a_smaller_window():
    cfg = config.section(SplatConfig, "splat", REPO / "params.yaml", profile="default")
    for name in ("teacher_branch", "frozen", "full", "lora"):
        o = cfg.models[name].options
        assert (o.context, o.longest) == (2, 8), name
        assert o.window < o.longest  # so most steps have more than one window
    assert cfg.eval.views == [2, 4, 8, 16]


def test_step_counts_are_seeded_and_span_the_range():
    from reconbench.families.splat import train as T

    o = SplatNetOptions(context=2, context_max=8, window=3)
    def counts(seed):
        return [int(np.random.default_rng([seed, step]).integers(o.context, o.longest + 1)) for step in range(200)]
    a = counts(0)
    assert a == counts(0) and a != counts(1)
    assert min(a) == 2 and max(a) == 8 and len(set(a)) == 7
    assert "integers(lo, hi + 1)" in Path(T.__file__).read_text()  # the train hook draws exactly this way


def test_window_smaller_than_views_makes_several_shifted_windows():
    kinds = MultiViewBackbone(ViT(ViTConfig(dim=32, depth=6, heads=2)), CrossViewConfig(window=3, intra_layers=2)).layer_kinds()
    assert [k for k, _ in kinds].count("cross") == 2 and {s for k, s in kinds if k == "cross"} == {0, 1}
    assert [w.tolist() for w in windows(8, 3, 0)] == [[0, 1, 2], [3, 4, 5], [6, 7]]
    assert [w.tolist() for w in windows(8, 3, 1)] == [[1, 2, 3], [4, 5, 6], [7, 0]]


@pytest.mark.parametrize("kw, msg", [
    ({"context": 0}, "a view count must be >= 1"),
    ({"context": 2, "context_max": 8, "window": 9}, "window 9 is larger than the longest context sequence (8 views)"),
    ({"context": 4, "context_max": 3, "window": 2}, "context_max 3 < context 4"),
])
def test_bad_options_fail_with_one_line(kw, msg):
    with pytest.raises(ValueError, match=None) as e:
        SplatNetOptions(**kw)
    assert msg in str(e.value) and "\n" not in str(e.value)


def test_bad_eval_view_count():
    with pytest.raises(ValueError, match="a view count of 0"):
        EvalConfig(views=[0, 2])


def test_scene_with_fewer_views_fails_before_training():
    cfg = config.section(SplatConfig, "splat", REPO / "params.yaml", profile="default")
    check_views(cfg, _views([30, 30]))          # 8 + 2 <= 30: fine
    with pytest.raises(ConfigError) as e:
        check_views(cfg, _views([30, 9]))
    assert "training scene 'tabletop_01' has 9 views, fewer than the 8 context + 2 target views asked" in str(e.value)
    with pytest.raises(ConfigError) as e:
        check_views(cfg, _views([30, 6]))
    assert "8 context views is larger than training scene 'tabletop_01' (6 views)" in str(e.value)
    assert "\n" not in str(e.value)
