"""Tabletop class / instance masks: consistent with the depth maps and the scene's geometry."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest

from reconbench.scene import Scene
from reconbench.synthetic.tabletop import CLASSES, ingest


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    src = types.SimpleNamespace(name="tt", options={"n_scenes": 1, "views": 3, "width": 48, "height": 40})
    names = ingest(src, root, types.SimpleNamespace(seed=0))
    return [Scene.open(root / n) for n in names]


def test_masks_follow_depth_and_geometry(scenes):
    sc = scenes[0]
    legend = json.loads((sc.root / "masks" / "classes.json").read_text())
    assert legend["classes"] == list(CLASSES)
    assert len(legend["instance_class"]) == len(sc.info.extra["objects"]) + 1  # background + ground + objects
    seen_objects = set()
    for cam in sc.cameras():
        cls, inst = sc.load_masks(cam.view)
        depth = sc.load_depth(cam.view)
        assert cls.shape == inst.shape == depth.shape and cls.dtype == np.uint8
        assert np.array_equal(cls == 0, np.isnan(depth))  # background exactly where no ray hits
        assert np.array_equal(np.array(legend["instance_class"])[inst], cls)
        # back-project: table pixels lie on z = 0 (its top), object pixels above it
        v, u = np.nonzero(~np.isnan(depth))
        d = depth[v, u].astype(np.float64)
        x_cam = np.stack([(u - cam.cx) / cam.fx * d, (v - cam.cy) / cam.fy * d, d], 1)
        z_world = ((x_cam - cam.t) @ cam.R)[:, 2]
        table = cls[v, u] == 1
        assert np.abs(z_world[table]).max() < 2e-3
        assert (z_world[~table] > -2e-3).all() and np.median(z_world[~table]) > 0.01
        seen_objects |= set(np.unique(inst[inst >= 2]).tolist())
    assert len(seen_objects) >= 2
