"""Parameters of the discrete design: the pinned defaults, their checks, and the stability argument for the
master's contraction (the sampled sliding-variable loop stays stable for every true mass in the bounds)."""

import numpy as np
import pytest

from hil.control.discrete_params import DiscreteMasterParams, DiscreteSlaveParams, Stretch, robust_contraction
from hil.control.paper_master import MasterControllerParams
from hil.control.paper_slave import SlaveControllerParams


def test_defaults_are_pinned():
    assert MasterControllerParams().law == "discrete" and SlaveControllerParams().law == "discrete"
    assert DiscreteMasterParams() == DiscreteMasterParams(
        delay_periods=1, contraction=0.0, margin=0.5, integral=0.1, recovery_s=0.02
    )
    assert DiscreteSlaveParams() == DiscreteSlaveParams(
        delay_periods=1, bandwidth=0.1, velocity_gain=0.1, acceleration_lead=0.5, recovery_s=0.02
    )


def test_the_stretch_follows_an_overrun_and_relaxes_with_the_recovery_time():
    st = Stretch(1e-3, 0.1)
    assert st.update(None) == 1.0 and st.update(0.5e-3) == 1.0  # a short step is not stretched
    assert st.update(4e-3) == pytest.approx(4.0)
    n = [st.update(1e-3) for _ in range(100)]  # 0.1 s of on-time steps: 1 + 3 exp(-t / 0.1 s)
    assert n[-1] == pytest.approx(1.0 + 3.0 * np.exp(-1.0), rel=1e-9)
    assert all(a > b for a, b in zip(n, n[1:], strict=False))
    assert st.update(2e-3) == pytest.approx(1.0 + (n[-1] - 1.0) * np.exp(-0.02))  # 2.08: above the step's 2
    once = Stretch(1e-3, 0.0)  # no recovery: only the long step itself
    assert once.update(3e-3) == 3.0 and once.update(1e-3) == 1.0


def test_robust_contraction_from_the_mass_bounds():
    r = MasterControllerParams().mass_bounds.ratio_sqrt  # sqrt(0.9 / 0.1) = 3
    assert robust_contraction(r, 1, 0.5) == pytest.approx(0.5 / (3 - 1))
    assert robust_contraction(r, 0, 0.5) == pytest.approx(0.5 * 2 / 3)
    assert robust_contraction(1.0, 1, 0.5) == 1.0  # exact mass: deadbeat
    assert robust_contraction(1.2, 0, 0.9) == 1.0


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (lambda: MasterControllerParams(law="fast"), "law: must be one of discrete, sampled"),
        (lambda: DiscreteMasterParams(delay_periods=2).check("d"), "d.delay_periods"),
        (lambda: DiscreteMasterParams(contraction=1.5).check("d"), "d.contraction"),
        (lambda: DiscreteMasterParams(margin=1.0).check("d"), "d.margin"),
        (lambda: DiscreteMasterParams(integral=-0.1).check("d"), "d.integral"),
        (lambda: DiscreteSlaveParams(bandwidth=0.0).check("d"), "d.bandwidth"),
        (lambda: DiscreteSlaveParams(velocity_gain=3.0).check("d"), "d.velocity_gain"),
        (lambda: DiscreteSlaveParams(acceleration_lead=-1.0).check("d"), "d.acceleration_lead"),
        (lambda: DiscreteSlaveParams(recovery_s=-0.1).check("d"), "d.recovery_s"),
        (lambda: DiscreteMasterParams(recovery_s=-1.0).check("d"), "d.recovery_s"),
        (lambda: SlaveControllerParams(law=""), "law: must be one of"),
    ],
)
def test_out_of_range_values_are_refused_by_name(params, message):
    with pytest.raises(ValueError, match=message):
        params()


def spectral_radius(lam: float, mu: float, rho: float, delay_periods: int) -> float:
    """The sampled loop of s under the discrete reaching law, normalised w = dt u_1 / M_hat: the true plant
    moves s by -rho w of the period before (delay 1) or of this one (delay 0); state (s_k, w_k-1, I_k-1)."""
    s_hat = np.array([1.0, -float(delay_periods), 0.0])
    integral = s_hat + np.array([0.0, 0.0, 1.0])
    w = lam * s_hat + mu * integral
    first = np.array([1.0, -rho, 0.0]) if delay_periods else np.array([1.0, 0.0, 0.0]) - rho * w
    return float(max(abs(np.linalg.eigvals(np.array([first, w, integral])))))


@pytest.mark.parametrize("delay_periods", [0, 1])
def test_default_contraction_is_stable_for_every_true_mass_in_the_bounds(delay_periods):
    p = MasterControllerParams()
    r = p.mass_bounds.ratio_sqrt
    lam = robust_contraction(r, delay_periods, p.discrete.margin)
    mu = p.discrete.integral * lam
    rhos = np.linspace(1.0 / r, r, 200)  # rho = M_hat / M for M in [M_min, M_max]
    assert max(spectral_radius(lam, mu, rho, delay_periods) for rho in rhos) < 0.96
    # and the limit is real: twice the limit is unstable at the lightest mass
    assert spectral_radius(2.0 * lam / p.discrete.margin, 0.0, r, delay_periods) > 1.0
