"""Procedural scene generators. `ring_scene.render_mesh` is the shared ray-casting renderer."""

from reconbench.synthetic.ring_scene import MeshRenderer, render_mesh, value_noise_texture

__all__ = ["MeshRenderer", "render_mesh", "value_noise_texture"]
