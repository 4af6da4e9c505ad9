"""Grid LSTM: the wavefront kernel equals the cell-by-cell reference; cell, causality and patch checks."""

from __future__ import annotations

import itertools

import pytest
import torch

from reconbench.families.mono_depth.grid_lstm import (GridBlock, GridLSTM, GridLSTMConfig, check_patch,
                                                      lstm_update, patchify, wavefront_plan)


COMBOS_2D = list(itertools.product(["sequential", "parallel"], [False, True], [False, True], ["paper", "seed"],
                                   [1, 2, 4]))
COMBOS_1D = list(itertools.product(["sequential", "parallel"], [False, True], [False, True], ["paper", "seed"],
                                   [1, 2]))


def _outputs_and_grads(net: GridLSTM, x: torch.Tensor, g: torch.Tensor, kernel: str):
    net.cfg.kernel = kernel
    y = net(x)
    grads = torch.autograd.grad((y * g).sum(), [x, *net.parameters()])
    return y, grads


# the wavefront kernel's slot layout depends on the grid's shape: taller than wide and one-row /
# one-column grids too (a subset of the combinations, for time)
OTHER_GRIDS = [(2, g, c) for g in [(4, 3), (1, 4), (4, 1)] for c in COMBOS_2D[::7]]


@pytest.mark.parametrize("spatial,grid,combo", [(2, (3, 4), c) for c in COMBOS_2D] + [(1, (5,), c) for c in COMBOS_1D]
                         + OTHER_GRIDS)
def test_wavefront_equals_cell_by_cell(spatial, grid, combo):
    """Same outputs and same gradients (input and every weight) to 1e-5, every option combination.

    In float64, so the check is on the algorithm: float32 differs by summation order alone (~1e-6 relative).
    """
    multidir, priority, tie, cell_output, directions = combo
    cfg = GridLSTMConfig(hidden=4, layers=2, directions=directions, multidir=multidir, priority=priority,
                         tie_depth=tie, cell_output=cell_output)
    torch.manual_seed(len(grid) * 100 + (COMBOS_2D if spatial == 2 else COMBOS_1D).index(combo))
    net = GridLSTM(5, cfg, spatial=spatial).double()
    for p in net.parameters():  # larger than the init, so the gates are far from 0.5 and the options matter
        torch.nn.init.normal_(p, std=0.7)
    x = torch.randn(2, *grid, 5, dtype=torch.float64, requires_grad=True)
    g = torch.randn(2, *grid, net.out_features, dtype=torch.float64)
    y_ref, g_ref = _outputs_and_grads(net, x, g, "cell")
    y_wav, g_wav = _outputs_and_grads(net, x, g, "wavefront")
    assert y_ref.shape == (2, *grid, net.out_features)
    torch.testing.assert_close(y_wav, y_ref, atol=1e-5, rtol=0)
    for a, b in zip(g_wav, g_ref):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)


def test_options_change_the_function():
    """Each option is live: priority, the seed's cell output, and directions change the outputs."""
    torch.manual_seed(0)
    x = torch.randn(1, 3, 3, 4)

    def run(**kw):
        torch.manual_seed(1)
        net = GridLSTM(4, GridLSTMConfig(hidden=3, layers=2, **kw))
        for p in net.parameters():
            torch.nn.init.normal_(p, std=0.7)
        return net(x)

    base = run()
    assert not torch.allclose(base, run(priority=True))
    assert not torch.allclose(base, run(cell_output="seed"))
    assert not torch.allclose(base, run(directions=1))


def test_lstm_update_known_values():
    """Zero pre-activations: every gate is 0.5 and g_c = 0, so m' = m/2; the paper and the seed differ in h'."""
    m = torch.tensor([[2.0, -1.0]])
    z = torch.zeros(1, 4, 2)
    h_paper, m2 = lstm_update(z, m, "paper")
    h_seed, _ = lstm_update(z, m, "seed")
    torch.testing.assert_close(m2, torch.tensor([[1.0, -0.5]]))
    torch.testing.assert_close(h_paper, 0.5 * torch.tanh(torch.tensor([[1.0, -0.5]])))
    torch.testing.assert_close(h_seed, torch.tanh(0.5 * torch.tensor([[1.0, -0.5]])))


def test_one_layer_sees_only_its_past():
    """A single top-left scan: the output at (i, j) depends on inputs (a, b) with a <= i and b <= j only."""
    torch.manual_seed(0)
    net = GridLSTM(2, GridLSTMConfig(hidden=3, layers=1, directions=1))
    x = torch.randn(1, 3, 4, 2, requires_grad=True)
    for i, j in [(0, 0), (1, 2), (2, 3)]:
        (g,) = torch.autograd.grad(net(x)[0, i, j].sum(), [x])
        depends = g[0].abs().sum(-1) > 0
        expected = torch.zeros(3, 4, dtype=torch.bool)
        expected[: i + 1, : j + 1] = True
        assert torch.equal(depends, expected), (i, j)


def test_four_directions_see_everything():
    """Four sequential corner scans: every output depends on every input."""
    torch.manual_seed(0)
    net = GridLSTM(2, GridLSTMConfig(hidden=3, layers=4, directions=4))
    x = torch.randn(1, 3, 4, 2, requires_grad=True)
    (g,) = torch.autograd.grad(net(x)[0, 0, 0].sum(), [x])
    assert bool((g[0].abs().sum(-1) > 0).all())


def test_wavefront_plan_steps():
    """An H x W grid takes H + W - 1 steps, each cell once, predecessors on the previous anti-diagonal."""
    cells, preds, inverse, runs = wavefront_plan((3, 5))
    assert len(cells) == 3 + 5 - 1
    assert sorted(torch.cat(cells).tolist()) == list(range(15))
    assert torch.equal(torch.cat(cells)[inverse], torch.arange(15))
    assert [len(c) for c in cells] == [1, 2, 3, 3, 3, 2, 1]


def test_tied_weights_share_one_block():
    tied = GridLSTM(4, GridLSTMConfig(hidden=3, layers=4, tie_depth=True))
    untied = GridLSTM(4, GridLSTMConfig(hidden=3, layers=4))
    assert len(tied.blocks) == 1 and len(untied.blocks) == 4
    assert isinstance(tied.blocks[0], GridBlock)


def test_patchify_layout_and_errors():
    img = torch.arange(2 * 4 * 6, dtype=torch.float32).reshape(1, 2, 4, 6)
    p = patchify(img, 2)
    assert p.shape == (1, 2, 3, 8)
    # patch (1, 2) of channel 0 is rows 2-3, cols 4-5
    torch.testing.assert_close(p[0, 1, 2, :4], img[0, 0, 2:4, 4:6].reshape(-1))
    with pytest.raises(ValueError, match="not divisible by the patch size 4"):
        patchify(img, 4)
    with pytest.raises(ValueError, match="larger than the image"):
        check_patch(4, 6, 8)


@pytest.mark.parametrize("bad", [dict(directions=3), dict(multidir="diagonal"), dict(kernel="fast"),
                                 dict(cell_output="x"), dict(hidden=0)])
def test_config_rejects_bad_options(bad):
    with pytest.raises(ValueError):
        GridLSTMConfig(**bad)


def test_sequence_grid_rejects_four_directions():
    with pytest.raises(ValueError, match="corners"):
        GridLSTM(3, GridLSTMConfig(directions=4), spatial=1)


@pytest.mark.parametrize("grid", [(3, 5), (5, 3), (1, 4), (4, 1), (6,)])
def test_slot_layout_matches_the_plan(grid):
    """Each cell's slot minus shift[k] is its predecessor's slot along k (per wavefront_plan), or a slot
    that no cell owns at the border; the steps list the plan's cells in order."""
    from reconbench.families.mono_depth.grid_lstm import SlotLayout

    cells, preds, _, _ = wavefront_plan(grid)
    lay = SlotLayout.of(grid)
    assert [n for _, n, _ in lay.steps] == [len(c) for c in cells]
    own = lay.own.tolist()
    assert len(set(own)) == len(own) and max(own) - min(lay.shift) < lay.slots
    for t, (o, n, _) in enumerate(lay.steps):
        for p in range(n):
            for k, d in enumerate(lay.shift):
                pred_slot = own[o + p] + d
                if t > 0 and preds[t][p, k] < len(cells[t - 1]):
                    assert pred_slot == own[lay.steps[t - 1][0] + int(preds[t][p, k])]
                else:
                    assert pred_slot not in own and pred_slot >= 0
