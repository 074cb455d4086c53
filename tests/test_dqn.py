"""The learner (`crs_mujoco.learn.dqn`): masked choices, the ensemble, Adam, replay, the TD update.

The update is checked against hand-set networks whose Q-values are their biases, so
every TD target is a number written in the test; the mask is proven to matter by
giving a disallowed move the largest Q-value.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from crs_mujoco.learn import dqn as dqn_module
from crs_mujoco.learn.dqn import (
    DQNConfig,
    EnsembleMLP,
    MemberAdam,
    ReplayBuffer,
    SideLearner,
    masked_argmax,
    masked_max,
)

CPU = torch.device("cpu")
PROPS = settings(max_examples=100, deadline=None)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ---------------------------------------------------------------- masked_argmax / masked_max


@st.composite
def q_and_mask(draw):
    rows = draw(st.integers(1, 6))
    moves = draw(st.integers(1, 13))
    # few distinct values, so that ties are common
    q = draw(
        st.lists(
            st.lists(st.sampled_from([-2.0, -1.0, 0.0, 0.5, 3.0]), min_size=moves, max_size=moves),
            min_size=rows,
            max_size=rows,
        )
    )
    mask = draw(
        st.lists(
            st.lists(st.booleans(), min_size=moves, max_size=moves), min_size=rows, max_size=rows
        )
    )
    mask = np.array(mask, dtype=bool)
    # every row allows at least one move (hover in the game)
    forced = draw(st.lists(st.integers(0, moves - 1), min_size=rows, max_size=rows))
    mask[np.arange(rows), forced] = True
    return np.array(q, dtype=np.float32), mask


@PROPS
@given(q_and_mask())
def test_masked_argmax_picks_the_lowest_allowed_index_of_the_allowed_maximum(data):
    q, mask = data
    choice = masked_argmax(torch.as_tensor(q), torch.as_tensor(mask)).numpy()
    for row in range(len(q)):
        allowed = np.flatnonzero(mask[row])
        best = q[row, allowed].max()
        expected = allowed[q[row, allowed] == best][0]
        assert mask[row, choice[row]], "a disallowed move was chosen"
        assert choice[row] == expected


@PROPS
@given(q_and_mask())
def test_masked_max_is_the_maximum_over_the_allowed_moves_only(data):
    q, mask = data
    best = masked_max(torch.as_tensor(q), torch.as_tensor(mask)).numpy()
    for row in range(len(q)):
        assert best[row] == q[row, mask[row]].max()


def test_masked_choice_ignores_a_disallowed_move_with_the_largest_value():
    q = torch.tensor([[9.0, 1.0, 2.0, 2.0], [5.0, 5.0, 5.0, 100.0]])
    mask = torch.tensor([[False, True, True, True], [True, True, True, False]])
    assert masked_argmax(q, mask).tolist() == [2, 0]
    assert masked_max(q, mask).tolist() == [2.0, 5.0]


def test_masked_choice_works_on_ensemble_shaped_batches():
    q = torch.arange(2 * 3 * 4, dtype=torch.float32).reshape(2, 3, 4)
    mask = torch.zeros(2, 3, 4, dtype=torch.bool)
    mask[..., 0] = True
    mask[1, 2, 2] = True
    assert masked_argmax(q, mask).tolist() == [[0, 0, 0], [0, 0, 2]]
    assert masked_max(q, mask).shape == (2, 3)


# ---------------------------------------------------------------- EnsembleMLP


def test_ensemble_members_equal_separately_built_single_members():
    seeds = [5, 7, 123456789]
    hidden = (16, 8)
    ensemble = EnsembleMLP(seeds, 6, 9, hidden)
    singles = [EnsembleMLP([s], 6, 9, hidden) for s in seeds]
    assert ensemble.members == 3
    for layer in range(len(hidden) + 1):
        for m, single in enumerate(singles):
            assert torch.equal(ensemble.weights[layer][m], single.weights[layer][0])
            assert torch.equal(ensemble.biases[layer][m], single.biases[layer][0])
    x = torch.randn(3, 10, 6, generator=torch.Generator().manual_seed(0))
    out = ensemble(x)
    assert out.shape == (3, 10, 9)
    for m, single in enumerate(singles):
        torch.testing.assert_close(out[m], single(x[m : m + 1])[0], rtol=0, atol=1e-6)


@pytest.mark.parametrize("hidden", [(64, 64), (8,), ()])
def test_narrow_layers_computed_padded_give_the_plain_products_and_gradients(hidden):
    """Layers narrower than PAD_OUTPUTS_TO outputs (the moves; here also a hidden layer of
    8) are computed padded: the outputs and the weight gradients are those of plain
    per-member products, to rounding."""
    from crs_mujoco.learn.ensemble import PAD_OUTPUTS_TO

    assert 9 < PAD_OUTPUTS_TO and 13 < PAD_OUTPUTS_TO
    ensemble = EnsembleMLP([3, 4], 6, 9, hidden)
    x = torch.randn(2, 64, 6, generator=torch.Generator().manual_seed(1))
    out = ensemble(x)
    out.square().sum().backward()
    ref_w = [w.detach().clone().requires_grad_(True) for w in ensemble.weights]
    ref_b = [b.detach().clone().requires_grad_(True) for b in ensemble.biases]
    h = x
    for i, (w, b) in enumerate(zip(ref_w, ref_b)):
        h = torch.stack([h[m] @ w[m] + b[m] for m in range(2)])
        h = h.relu() if i < len(ref_w) - 1 else h
    assert out.shape == h.shape == (2, 64, 9)
    torch.testing.assert_close(out, h, rtol=1e-5, atol=1e-6)
    h.square().sum().backward()
    for p, ref in zip([*ensemble.weights, *ensemble.biases], [*ref_w, *ref_b]):
        assert p.grad.shape == p.shape
        torch.testing.assert_close(p.grad, ref.grad, rtol=1e-5, atol=1e-5)


def test_ensemble_init_depends_on_the_seed_and_is_bounded_like_linear():
    a = EnsembleMLP([1], 4, 9, (32,))
    b = EnsembleMLP([1], 4, 9, (32,))
    c = EnsembleMLP([2], 4, 9, (32,))
    assert torch.equal(a.weights[0], b.weights[0])
    assert not torch.equal(a.weights[0], c.weights[0])
    for fan_in, w, bias in zip((4, 32), a.weights, a.biases):
        bound = 1 / math.sqrt(fan_in)
        assert w.abs().max() <= bound and bias.abs().max() <= bound


def test_a_narrower_member_is_the_member_built_alone_padded_with_zero_rows():
    seeds, widths = [5, 7, 9], [6, 4, 1]
    ensemble = EnsembleMLP(seeds, 6, 9, (16,), in_dims=widths)
    x = torch.randn(3, 10, 6, generator=torch.Generator().manual_seed(0))
    for m, (seed, d) in enumerate(zip(seeds, widths)):
        alone = EnsembleMLP([seed], d, 9, (16,))
        w0 = ensemble.weights[0][m]
        assert torch.equal(w0[:d], alone.weights[0][0])  # drawn with its own fan-in
        assert torch.equal(w0[d:], torch.zeros(6 - d, 16))
        for layer in range(2):
            assert torch.equal(ensemble.biases[layer][m], alone.biases[layer][0])
        assert torch.equal(ensemble.weights[1][m], alone.weights[1][0])
        padded = torch.cat([x[m : m + 1, :, :d], torch.zeros(1, 10, 6 - d)], -1)
        torch.testing.assert_close(
            ensemble(padded, slice(m, m + 1))[0], alone(x[m : m + 1, :, :d])[0], rtol=0, atol=1e-6
        )


def test_zero_rows_of_a_narrower_member_stay_zero_under_updates():
    learner = SideLearner(
        DQNConfig(batch_size=4, buffer_size=16), [1, 2], 5, 9, torch.device("cpu"), [5, 3]
    )
    rng = np.random.default_rng(0)
    obs = rng.random((16, 5), dtype=np.float32)
    obs[8:, 3:] = 0.0  # member 1's observations, zero-padded from 3 to 5
    member = np.repeat([0, 1], 8)
    learner.buffer.add(
        member,
        obs,
        rng.integers(0, 9, 16),
        rng.random(16),
        obs,
        np.ones((16, 9), bool),
        np.zeros(16, bool),
    )
    for _ in range(5):
        learner.update(np.ones(2, bool), rng.random((2, 4)))
    w0 = learner.online.weights[0]
    assert torch.equal(w0[1, 3:], torch.zeros(2, 64))
    assert not torch.equal(w0[0, 3:], torch.zeros(2, 64))  # a full-width member uses its rows


def test_member_widths_are_checked():
    with pytest.raises(ValueError, match="in_dims must give 2 input widths in 1..6"):
        EnsembleMLP([1, 2], 6, 9, (8,), in_dims=[6, 7])
    with pytest.raises(ValueError, match="in_dims must give 2 input widths"):
        EnsembleMLP([1, 2], 6, 9, (8,), in_dims=[6])


def test_ensemble_members_do_not_share_gradients():
    net = EnsembleMLP([0, 1], 3, 4, (5,))
    x = torch.randn(2, 7, 3)
    net(x)[0].sum().backward()
    for p in net.parameters():
        assert p.grad[1].abs().max() == 0
        assert p.grad[0].abs().max() > 0


# ---------------------------------------------------------------- MemberAdam


def _grads(shapes, step: int) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(1000 + step)
    return [torch.randn(s, generator=g) for s in shapes]


@pytest.mark.parametrize("lr, eps, betas", [(1e-2, 1e-8, (0.9, 0.999)), (3e-3, 1e-4, (0.5, 0.9))])
def test_member_adam_equals_torch_adam_for_each_member_and_leaves_inactive_ones_alone(
    lr, eps, betas
):
    net = EnsembleMLP([3, 4, 5], 4, 6, (8,))
    params = list(net.parameters())
    start = [p.detach().clone() for p in params]
    opt = MemberAdam(params, lr=lr, eps=eps, betas=betas)
    # member 0 steps every time, member 1 every other time, member 2 never
    pattern = [[True, True, False], [True, False, False]] * 3
    refs, ref_opts = [], []
    for m in range(2):
        copy = [torch.nn.Parameter(s[m].clone()) for s in start]
        refs.append(copy)
        ref_opts.append(torch.optim.Adam(copy, lr=lr, eps=eps, betas=betas))
    for step, active in enumerate(pattern):
        grads = _grads([p.shape for p in params], step)  # non-zero for every member
        for p, g in zip(params, grads):
            p.grad = g.clone()
        opt.step(torch.tensor(active))
        for m in range(2):
            if active[m]:
                for q, g in zip(refs[m], grads):
                    q.grad = g[m].clone()
                ref_opts[m].step()
    for m in range(2):
        for p, q in zip(params, refs[m]):
            torch.testing.assert_close(p[m].detach(), q.detach(), rtol=0, atol=1e-6)
        assert any(not torch.equal(p[m], s[m]) for p, s in zip(params, start))
    for p, s in zip(params, start):
        assert torch.equal(p[2], s[2]), "an inactive member changed"
    assert opt.step_count.tolist() == [6, 3, 0]


def test_member_adam_state_round_trip():
    net = EnsembleMLP([0, 1], 2, 3, ())
    params = list(net.parameters())
    opt = MemberAdam(params, lr=1e-2, eps=1e-8)
    for p in params:
        p.grad = torch.ones_like(p)
    opt.step(torch.tensor([True, False]))
    other = MemberAdam([torch.nn.Parameter(p.detach().clone()) for p in params], 1e-2, 1e-8)
    other.load_state_dict(opt.state_dict())
    assert torch.equal(other.step_count, opt.step_count)
    for a, b in zip(other.m + other.v, opt.m + opt.v):
        assert torch.equal(a, b)


# ---------------------------------------------------------------- ReplayBuffer


def _add(buf: ReplayBuffer, members, ids) -> None:
    """Add rows whose every field encodes the integer `id` of the row."""
    ids = np.asarray(ids, dtype=np.float32)
    n = len(ids)
    buf.add(
        np.asarray(members, dtype=np.int64),
        np.repeat(ids[:, None], buf.obs.shape[-1], 1),
        ids.astype(np.int64),
        ids.astype(np.float64),
        np.repeat(-ids[:, None], buf.obs.shape[-1], 1),
        np.ones((n, buf.next_allowed.shape[-1]), dtype=bool),
        (ids % 2).astype(bool),
    )


def test_replay_rows_land_in_their_members_ring_in_order():
    buf = ReplayBuffer(members=3, capacity=4, obs_dim=2, n_moves=5, device=CPU)
    _add(buf, [1, 0, 1, 2, 1], [10, 11, 12, 13, 14])
    assert buf.size.tolist() == [1, 3, 1]
    assert buf.ptr.tolist() == [1, 3, 1]
    assert buf.action[0, :1].tolist() == [11]
    assert buf.action[1, :3].tolist() == [10, 12, 14]
    assert buf.action[2, :1].tolist() == [13]
    assert buf.obs[1, 2].tolist() == [14.0, 14.0]
    assert buf.next_obs[1, 2].tolist() == [-14.0, -14.0]
    assert buf.reward[1, :3].tolist() == [10.0, 12.0, 14.0]
    assert buf.terminal[1, :3].tolist() == [0.0, 0.0, 0.0]
    assert buf.terminal[0, 0].item() == 1.0
    _add(buf, [], [])  # nothing to add is fine
    assert buf.size.tolist() == [1, 3, 1]


def test_replay_ring_wraps_around_at_capacity():
    buf = ReplayBuffer(members=2, capacity=3, obs_dim=1, n_moves=2, device=CPU)
    _add(buf, [0, 0], [1, 2])
    _add(buf, [0, 0, 0, 1], [3, 4, 5, 6])
    # member 0 got 5 rows: slots 0, 1, 2, 0, 1
    assert buf.action[0].tolist() == [4, 5, 3]
    assert buf.size.tolist() == [3, 1]
    assert buf.ptr.tolist() == [2, 1]
    _add(buf, [0], [7])
    assert buf.action[0].tolist() == [4, 5, 7]
    assert buf.ptr.tolist() == [0, 1]
    assert buf.size.tolist() == [3, 1]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.lists(st.integers(0, 2), max_size=3), min_size=1, max_size=12),
    st.lists(st.floats(0, 1, exclude_max=True), min_size=5, max_size=5),
)
def test_replay_matches_a_reference_ring_and_samples_only_filled_slots(adds, u):
    capacity = 3
    buf = ReplayBuffer(members=3, capacity=capacity, obs_dim=2, n_moves=3, device=CPU)
    ring = [[None] * capacity for _ in range(3)]
    ptr, size = [0, 0, 0], [0, 0, 0]
    next_id = 1
    for members in adds:
        ids = list(range(next_id, next_id + len(members)))
        next_id += len(members)
        _add(buf, members, ids)
        for m, i in zip(members, ids):
            ring[m][ptr[m]] = i
            ptr[m] = (ptr[m] + 1) % capacity
            size[m] = min(size[m] + 1, capacity)
        assert buf.ptr.tolist() == ptr
        assert buf.size.tolist() == size
    for m in range(3):
        for slot in range(size[m]):
            assert buf.action[m, slot].item() == ring[m][slot]
    obs, action, reward, next_obs, next_allowed, terminal = buf.sample(
        np.array([u, u, u], dtype=np.float64)
    )
    assert obs.shape == (3, 5, 2) and action.shape == (3, 5) and next_allowed.shape == (3, 5, 3)
    for m in range(3):
        filled = {ring[m][s] for s in range(size[m])}
        for j in range(5):
            if size[m]:
                assert action[m, j].item() in filled
                # rows are floor(u * size)
                assert action[m, j].item() == ring[m][int(u[j] * size[m])]
                assert reward[m, j].item() == action[m, j].item()
                assert obs[m, j, 0].item() == -next_obs[m, j, 0].item() == action[m, j].item()


def test_replay_sample_rows_are_floor_of_u_times_size():
    buf = ReplayBuffer(members=1, capacity=10, obs_dim=1, n_moves=2, device=CPU)
    _add(buf, [0, 0, 0, 0], [1, 2, 3, 4])
    _, action, *_ = buf.sample(np.array([[0.0, 0.2499, 0.25, 0.74, 0.75, 0.99999]]))
    assert action[0].tolist() == [1, 1, 2, 3, 4, 4]


# ---------------------------------------------------------------- SideLearner.update


def _bias_only_learner(n_moves: int = 4, **dqn) -> SideLearner:
    """A learner whose networks are one linear layer: Q(s, .) = the layer's bias."""
    cfg = DQNConfig(hidden=(), batch_size=3, buffer_size=8, **dqn)
    ln = SideLearner(cfg, [0, 1], obs_dim=2, n_moves=n_moves, device=CPU)
    with torch.no_grad():
        for net in (ln.online, ln.target):
            net.weights[0].zero_()
            net.biases[0].zero_()
    return ln


def _set_q(net: EnsembleMLP, member: int, values) -> None:
    with torch.no_grad():
        net.biases[0][member, 0] = torch.tensor(values, dtype=torch.float32)


def _one_transition_each(ln: SideLearner, action, reward, next_allowed, terminal) -> None:
    ln.buffer.add(
        np.array([0, 1]),
        np.array([[0.1, 0.2], [0.3, 0.4]], dtype=np.float32),
        np.asarray(action),
        np.asarray(reward, dtype=np.float64),
        np.array([[0.5, 0.6], [0.7, 0.8]], dtype=np.float32),
        np.asarray(next_allowed, dtype=bool),
        np.asarray(terminal, dtype=bool),
    )


GAMMA = 0.95


@pytest.mark.parametrize("double", [False, True])
def test_td_target_terminal_is_the_reward_alone(double):
    ln = _bias_only_learner(gamma=GAMMA, double=double)
    for net in (ln.online, ln.target):
        _set_q(net, 0, [50.0, 60.0, 70.0, 80.0])
    _one_transition_each(
        ln, [1, 1], [2.0, 2.0], [[True, True, True, True]] * 2, terminal=[True, True]
    )
    loss = ln.update(np.array([True, True]), np.zeros((2, 3)))
    # y = r = 2; q = 60 for member 0 and 0 for member 1
    assert loss.tolist() == pytest.approx([(60.0 - 2.0) ** 2, (0.0 - 2.0) ** 2], rel=1e-6)


def test_td_target_bootstraps_over_the_allowed_next_moves_only():
    ln = _bias_only_learner(gamma=GAMMA)
    # member 1: the disallowed move 0 has the largest target Q; the best allowed is 2.5
    _set_q(ln.target, 1, [100.0, -1.0, 2.5, 1.0])
    _set_q(ln.online, 1, [0.0, 0.0, 0.0, 7.0])
    _one_transition_each(
        ln,
        action=[0, 3],
        reward=[1.0, -0.5],
        next_allowed=[[True, True, True, True], [False, True, True, True]],
        terminal=[True, False],
    )
    loss = ln.update(np.array([True, True]), np.zeros((2, 3)))
    y1 = -0.5 + GAMMA * 2.5
    assert loss[1].item() == pytest.approx((7.0 - y1) ** 2, rel=1e-6)
    unmasked = -0.5 + GAMMA * 100.0
    assert loss[1].item() != pytest.approx((7.0 - unmasked) ** 2, rel=1e-3)
    assert loss[0].item() == pytest.approx(1.0, rel=1e-6)  # terminal: y = 1, q = 0


def test_double_dqn_scores_the_online_choice_with_the_target_net():
    ln = _bias_only_learner(gamma=GAMMA, double=True)
    allowed = [[True] * 4, [False, True, True, True]]
    # online picks move 3 among the allowed (0 is larger but disallowed); target scores it 1.0
    _set_q(ln.online, 1, [50.0, 0.0, 2.0, 3.0])
    _set_q(ln.target, 1, [100.0, -1.0, 2.5, 1.0])
    _one_transition_each(ln, [0, 2], [0.0, 4.0], allowed, terminal=[True, False])
    loss = ln.update(np.array([True, True]), np.zeros((2, 3)))
    y = 4.0 + GAMMA * 1.0
    assert loss[1].item() == pytest.approx((2.0 - y) ** 2, rel=1e-6)
    # plain DQN on the same data takes the target's best allowed move (2.5)
    plain = _bias_only_learner(gamma=GAMMA)
    _set_q(plain.online, 1, [50.0, 0.0, 2.0, 3.0])
    _set_q(plain.target, 1, [100.0, -1.0, 2.5, 1.0])
    _one_transition_each(plain, [0, 2], [0.0, 4.0], allowed, terminal=[True, False])
    loss_plain = plain.update(np.array([True, True]), np.zeros((2, 3)))
    assert loss_plain[1].item() == pytest.approx((2.0 - (4.0 + GAMMA * 2.5)) ** 2, rel=1e-6)


@pytest.mark.parametrize(
    "loss, error, expected",
    [
        ("mse", 3.0, 9.0),
        ("huber", 3.0, 2.5),  # |d| - 1/2 beyond 1
        ("mse", 0.5, 0.25),
        ("huber", 0.5, 0.125),  # d^2 / 2 within 1
        ("huber", 1.0, 0.5),  # the two pieces meet
    ],
)
def test_loss_value_mse_and_huber(loss, error, expected):
    ln = _bias_only_learner(loss=loss)
    _set_q(ln.online, 0, [error, 0.0, 0.0, 0.0])
    _set_q(ln.online, 1, [0.0, 0.0, 0.0, 0.0])
    _one_transition_each(ln, [0, 0], [0.0, 0.0], [[True] * 4] * 2, terminal=[True, True])
    out = ln.update(np.array([True, False]), np.zeros((2, 3)))
    assert out[0].item() == pytest.approx(expected, rel=1e-6)
    assert out[1].item() == 0.0  # inactive members report 0


def test_update_moves_only_the_active_members_weights():
    ln = _bias_only_learner()
    _one_transition_each(ln, [0, 1], [1.0, 1.0], [[True] * 4] * 2, terminal=[True, True])
    before = [p.detach().clone() for p in ln.online.parameters()]
    ln.update(np.array([False, True]), np.zeros((2, 3)))
    for p, b in zip(ln.online.parameters(), before):
        assert torch.equal(p[0], b[0])
    assert not torch.equal(ln.online.biases[0][1], before[1][1])
    assert ln.updates.tolist() == [0, 1]


@pytest.mark.parametrize("double", [False, True])
def test_an_update_of_the_active_members_alone_equals_the_full_update(monkeypatch, double):
    cfg = DQNConfig(hidden=(8,), batch_size=4, buffer_size=32, target_sync=3, double=double)
    rng = np.random.default_rng(1)
    member = np.repeat(np.arange(5), 6)
    data = (
        rng.random((30, 3), dtype=np.float32),
        rng.integers(0, 9, 30),
        rng.random(30),
        rng.random((30, 3), dtype=np.float32),
        rng.random((30, 9)) < 0.6,
        rng.random(30) < 0.2,
    )
    actives = [rng.random(5) < 0.5 for _ in range(8)] + [np.ones(5, bool)]
    uniforms = [rng.random((5, 4)) for _ in actives]
    results = []
    for below in (0.0, 2.0):  # never / always the active members alone
        monkeypatch.setattr(dqn_module, "SUBSET_BELOW", below)
        ln = SideLearner(cfg, [3, 4, 5, 6, 7], 3, 9, torch.device("cpu"))
        ln.buffer.add(member, *data)
        losses = [ln.update(a, u) for a, u in zip(actives, uniforms)]
        results.append((losses, [p.detach().clone() for p in ln.online.parameters()], ln))
    (la, wa, a), (lb, wb, b) = results
    for x, y in zip(la, lb):
        torch.testing.assert_close(x, y, rtol=0, atol=1e-7)
    for x, y in zip(wa, wb):
        torch.testing.assert_close(x, y, rtol=0, atol=1e-7)
    for x, y in zip(a.target.parameters(), b.target.parameters()):
        torch.testing.assert_close(x, y, rtol=0, atol=1e-7)
    assert a.updates.tolist() == b.updates.tolist()
    assert torch.equal(a.optim.step_count, b.optim.step_count)


def test_update_matches_a_reference_computation_with_hidden_layers():
    cfg = DQNConfig(hidden=(8, 8), batch_size=4, buffer_size=16, gamma=0.9, lr=1e-3)
    ln = SideLearner(cfg, [11, 12], obs_dim=3, n_moves=5, device=CPU)
    rng = np.random.default_rng(0)
    n = 10
    members = rng.integers(0, 2, n)
    ln.buffer.add(
        members,
        rng.normal(size=(n, 3)).astype(np.float32),
        rng.integers(0, 5, n),
        rng.normal(size=n),
        rng.normal(size=(n, 3)).astype(np.float32),
        rng.random((n, 5)) < 0.6,
        rng.random(n) < 0.3,
    )
    ln.buffer.next_allowed[..., 4] = True  # hover
    with torch.no_grad():  # a target net different from the online net
        for p in ln.target.parameters():
            p.add_(0.1)
    u = rng.random((2, 4))
    expected = []
    for m in range(2):
        rows = (u[m] * ln.buffer.size[m]).astype(np.int64)
        s, a = ln.buffer.obs[m, rows], ln.buffer.action[m, rows]
        r, s2 = ln.buffer.reward[m, rows], ln.buffer.next_obs[m, rows]
        ok, done = ln.buffer.next_allowed[m, rows], ln.buffer.terminal[m, rows]
        with torch.no_grad():
            q2 = ln.target(s2[None].expand(2, -1, -1))[m]
            q = ln.online(s[None].expand(2, -1, -1))[m]
        best = torch.stack([q2[j][ok[j]].max() for j in range(4)])
        y = r + 0.9 * (1 - done) * best
        expected.append(((q[torch.arange(4), a] - y) ** 2).mean().item())
    loss = ln.update(np.array([True, True]), u)
    assert loss.tolist() == pytest.approx(expected, rel=1e-5)


def test_target_sync_happens_every_target_sync_updates_of_each_member():
    cfg = DQNConfig(hidden=(4,), batch_size=1, buffer_size=4, target_sync=3, lr=1e-2)
    ln = SideLearner(cfg, [0, 1], obs_dim=2, n_moves=3, device=CPU)
    ln.buffer.add(
        np.array([0, 1]),
        np.ones((2, 2), dtype=np.float32),
        np.array([0, 1]),
        np.array([1.0, -1.0]),
        np.ones((2, 2), dtype=np.float32),
        np.ones((2, 3), dtype=bool),
        np.array([False, False]),
    )

    def synced(m: int) -> bool:
        return all(
            torch.equal(a[m], b[m]) for a, b in zip(ln.online.parameters(), ln.target.parameters())
        )

    initial_target = [p.detach().clone() for p in ln.target.parameters()]

    def target_is_initial(m: int) -> bool:
        return all(torch.equal(p[m], s[m]) for p, s in zip(ln.target.parameters(), initial_target))

    u = np.zeros((2, 1))
    steps = [
        # active, expected updates, member synced (target == online) after the step
        ([True, True], [1, 1], [False, False]),
        ([True, False], [2, 1], [False, False]),
        ([True, True], [3, 2], [True, False]),
        ([False, True], [3, 3], [True, True]),
        ([True, False], [4, 3], [False, True]),
        ([True, False], [5, 3], [False, True]),
    ]
    for active, updates, want in steps:
        ln.update(np.array(active), u)
        assert ln.updates.tolist() == updates
        assert [synced(0), synced(1)] == want
        for m in range(2):
            if updates[m] < 3:
                assert target_is_initial(m)
    # member 0's target still holds its weights from update 3 until update 6
    ln.update(np.array([True, False]), u)
    assert synced(0)


# ---------------------------------------------------------------- DQNConfig


def test_defaults_are_the_papers():
    cfg = DQNConfig()
    assert (cfg.lr, cfg.gamma, cfg.target_sync, cfg.loss) == (1e-4, 0.95, 1000, "mse")
    assert cfg.share_network and not cfg.double


def test_epsilon_schedule_values():
    cfg = DQNConfig(eps_start=1.0, eps_end=0.05, eps_decay_episodes=100)
    assert cfg.epsilon(0) == pytest.approx(1.0)
    assert cfg.epsilon(50) == pytest.approx(0.525)
    assert cfg.epsilon(100) == pytest.approx(0.05)
    assert cfg.epsilon(101) == pytest.approx(0.05)
    assert cfg.epsilon(10_000) == pytest.approx(0.05)
    np.testing.assert_allclose(cfg.epsilon(np.array([0, 25, 100, 400])), [1.0, 0.7625, 0.05, 0.05])


def test_epsilon_schedule_may_rise_or_stay_flat():
    flat = DQNConfig(eps_start=0.3, eps_end=0.3, eps_decay_episodes=1)
    assert flat.epsilon(0) == flat.epsilon(7) == pytest.approx(0.3)
    assert DQNConfig(eps_start=0.0, eps_end=1.0, eps_decay_episodes=4).epsilon(1) == 0.25


@pytest.mark.parametrize(
    "field, value",
    [
        ("hidden", (0,)),
        ("hidden", (64, "a")),
        ("hidden", (True,)),
        ("target_sync", 0),
        ("target_sync", True),
        ("batch_size", 0),
        ("buffer_size", 2.5),
        ("eps_decay_episodes", 0),
        ("learning_starts", -1),
        ("lr", 0.0),
        ("lr", math.nan),
        ("lr", math.inf),
        ("gamma", 1.5),
        ("gamma", -0.1),
        ("eps_start", 1.1),
        ("eps_end", -0.01),
        ("loss", "l1"),
    ],
)
def test_invalid_fields_are_named_in_the_error(field, value):
    with pytest.raises(ValueError, match=rf"DQNConfig\.{field}="):
        DQNConfig(**{field: value})


def test_batch_larger_than_the_buffer_is_refused():
    with pytest.raises(ValueError, match=r"DQNConfig\.batch_size=.*buffer_size"):
        DQNConfig(batch_size=65, buffer_size=64)


def test_hidden_given_as_a_list_becomes_a_tuple():
    assert DQNConfig(hidden=[32, 16]).hidden == (32, 16)
    assert DQNConfig(hidden=[32]) == DQNConfig(hidden=(32,))
