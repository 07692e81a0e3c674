"""SIGReg numerics: the Epps-Pulley integral, its null expectation, and its response to non-Gaussian latents."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.integrate import quad

from dalewm.model.sigreg import NUM_DIRECTIONS, SIGReg, epps_pulley, knots_and_weights


def _direct_integral(h: np.ndarray) -> float:
    """B * integral over [-3, 3] of |phi_emp(t) - exp(-t^2/2)|^2 exp(-t^2/2) dt, by adaptive quadrature."""
    b = len(h)

    def integrand(t):
        c = np.cos(t * h).mean() - np.exp(-t * t / 2)
        s = np.sin(t * h).mean()
        return b * (c * c + s * s) * np.exp(-t * t / 2)

    value, _ = quad(integrand, -3.0, 3.0, limit=200, epsabs=1e-12, epsrel=1e-12)
    return value


@pytest.mark.parametrize("kind", ["gaussian", "scaled", "shifted", "collapsed"])
def test_statistic_is_the_epps_pulley_integral_up_to_quadrature_error(kind):
    rng = np.random.default_rng(3)
    h = {"gaussian": rng.normal(size=64), "scaled": 2 * rng.normal(size=64),
         "shifted": rng.normal(size=64) + 0.5, "collapsed": np.full(64, 0.3)}[kind]
    exact = _direct_integral(h)
    proj = torch.tensor(h, dtype=torch.float64)[:, None]
    t17, w17 = knots_and_weights(17)
    t33, w33 = knots_and_weights(33)
    rule17 = epps_pulley(proj, t17, w17).item()
    rule33 = epps_pulley(proj, t33, w33).item()
    # The 17-knot rule differs from the integral only by the trapezoid rule's error, which the
    # difference to the rule with halved spacing bounds (Richardson: error ~ 4/3 |T_h - T_h/2|).
    assert abs(rule17 - exact) <= 2 * abs(rule17 - rule33) + 1e-9
    assert abs(rule17 - exact) <= 1e-2 * exact
    t_fine, w_fine = knots_and_weights(4001)
    assert epps_pulley(proj, t_fine, w_fine).item() == pytest.approx(exact, rel=1e-6)


def test_knots_and_weights_follow_the_spec():
    t, w = knots_and_weights()
    assert len(t) == 17
    np.testing.assert_allclose(t.numpy(), 3 * np.arange(17) / 16)
    dt = 3 / 16
    expected = np.full(17, 2 * dt)
    expected[[0, -1]] = dt
    np.testing.assert_allclose(w.numpy(), expected * np.exp(-t.numpy() ** 2 / 2))


def _null_expectation() -> float:
    """E[B |phi_emp(t) - phi(t)|^2] = 1 - exp(-t^2) for N(0, 1) samples, summed with the weights."""
    t, w = knots_and_weights()
    return float((w * (1 - torch.exp(-t.square()))).sum())


@pytest.mark.parametrize("batch", [64, 512])
def test_gaussian_latents_give_the_null_expectation_at_any_batch_size(batch):
    gen = torch.Generator().manual_seed(batch)
    values = [SIGReg(seed=i)(torch.randn(2, batch, 24, generator=gen)).item() for i in range(12)]
    assert np.mean(values) == pytest.approx(_null_expectation(), rel=0.15)


def test_discrepancy_per_sample_shrinks_with_batch_size_for_gaussian_latents():
    gen = torch.Generator().manual_seed(0)
    per_sample = {b: np.mean([SIGReg(seed=i)(torch.randn(1, b, 16, generator=gen)).item() / b for i in range(6)])
                  for b in (64, 256, 1024)}
    assert per_sample[64] > 2.5 * per_sample[256] > 2.5 ** 2 * per_sample[1024]


@pytest.mark.parametrize("transform", ["collapsed", "scaled", "shifted", "low_rank"])
def test_non_gaussian_latents_are_penalised_and_grow_with_batch_size(transform):
    gen = torch.Generator().manual_seed(1)
    values = {}
    for b in (128, 512):
        z = torch.randn(2, b, 16, generator=gen)
        z = {"collapsed": torch.zeros_like(z) + 0.1, "scaled": 2.5 * z, "shifted": z + 1.0,
             "low_rank": torch.cat([z[..., :2].repeat(1, 1, 8)], -1)}[transform]
        values[b] = SIGReg(seed=0)(z).item()
    assert values[128] > 10 * _null_expectation()
    assert values[512] > 3 * values[128]


def test_directions_come_from_the_regulariser_generator_only():
    torch.manual_seed(123)
    before = torch.get_rng_state()
    a, b = SIGReg(seed=5), SIGReg(seed=5)
    z = torch.randn(3, 32, 8)
    after_draw = torch.get_rng_state()
    assert torch.equal(a(z), b(z))
    assert torch.equal(torch.get_rng_state(), after_draw)  # forward draws nothing from the global stream
    assert not torch.equal(before, after_draw)  # (the randn above did)
    d1, d2 = a.directions(8), SIGReg(seed=6).directions(8)
    assert d1.shape == (8, NUM_DIRECTIONS)
    torch.testing.assert_close(d1.norm(dim=0), torch.ones(NUM_DIRECTIONS))
    assert not torch.equal(d1, d2)
    assert not torch.equal(a.directions(8), d1)  # fresh directions on every call


def test_generator_state_round_trip_reproduces_directions():
    a = SIGReg(seed=2)
    a.directions(4)
    state = a.state()
    expected = a.directions(4)
    b = SIGReg(seed=99)
    b.set_state(state)
    assert torch.equal(b.directions(4), expected)


def test_loss_averages_over_time_steps_and_directions():
    z = torch.randn(2, 40, 6, generator=torch.Generator().manual_seed(0))
    reg = SIGReg(num_directions=16, seed=4)
    a = SIGReg(num_directions=16, seed=4).directions(6)
    t, w = knots_and_weights()
    per_step = [epps_pulley(z[i] @ a, t.float(), w.float()).mean() for i in range(2)]
    torch.testing.assert_close(reg(z), torch.stack(per_step).mean())


def test_gradient_pushes_collapsed_latents_apart():
    z = (0.01 * torch.randn(1, 64, 8, generator=torch.Generator().manual_seed(0))).requires_grad_()
    loss = SIGReg(seed=0)(z)
    loss.backward()
    step = z - 0.01 * z.grad / z.grad.norm()
    assert step.std() > z.std()
    with pytest.raises(ValueError, match=r"\(T, B, D\)"):
        SIGReg()(torch.randn(4, 8))
