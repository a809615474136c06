"""The energy loop's account of the pack (ecobench/control/energy_account.py)."""

import numpy as np
import pytest

from ecobench.control.energy_account import EnergyAccount
from ecobench.errors import InputError
from ecobench.params.presets import load_preset

OCV = load_preset("forest-litio").battery.ocv_table
SOC_REF = 0.1


def account(soc_ref=SOC_REF, soc_min=0.0):
    return EnergyAccount(OCV.soc, OCV.volts, soc_ref=soc_ref, soc_min=soc_min)


def ocv(soc):
    return float(np.interp(soc, OCV.soc, OCV.volts))


def discharge(acct, xi_ref, k_loss, soc_start, soc_end, steps=4000, capacity_ah=45.0):
    """Drive the pack from soc_start to soc_end in equal-charge steps, with a battery whose loss at
    the same terminal energy goes as 1 / OCV^2 (``k_loss / OCV^2`` of the terminal energy).
    Returns the distance covered and the energy drawn; every step is measured by ``acct``."""
    distance = drawn_total = 0.0
    # the terminal energy per metre is the same at every SoC; the battery's part scales with the OCV
    xi_terminal = xi_ref / (1.0 + k_loss / ocv(SOC_REF) ** 2)
    edges = np.linspace(soc_start, soc_end, steps + 1)
    for hi, lo in zip(edges, edges[1:]):
        mid = 0.5 * (hi + lo)
        drawn = 3600.0 * capacity_ah * ocv(mid) * (hi - lo)        # chemical energy of the step
        terminal = drawn / (1.0 + k_loss / ocv(mid) ** 2)
        loss = drawn - terminal
        distance += terminal / xi_terminal
        drawn_total += drawn
        acct.measure(drawn, loss, mid)
    return distance, drawn_total


def test_without_a_measured_loss_share_the_account_is_the_chemical_energy():
    acct = account()
    assert acct.update() == 0.0      # nothing measured: the share stays 0
    for hi, lo in ((0.2, 0.0), (1.0, 0.5), (0.05, 0.049)):
        assert acct.factor(hi, lo) == 1.0
    assert acct.weight(0.0) == 1.0


def test_loss_share_recovered_from_steps_at_several_socs():
    """lambda referred to OCV(s_ref) is recovered exactly from steps taken anywhere in the charge."""
    k = 0.12 * ocv(SOC_REF) ** 2 / 0.88          # 12 % of the energy drawn at s_ref is battery loss
    acct = account()
    discharge(acct, 40.0, k, 0.2, 0.0)
    assert acct.update() == pytest.approx(0.12, rel=1e-9)
    assert acct.weight(SOC_REF) == pytest.approx(1.0, rel=1e-12)


def test_remaining_distance_accounts_for_the_rising_losses():
    """Remaining energy in reference Ws / xi(s_ref) is the distance the pack really covers down to
    soc_min; the plain chemical energy over-promises it when the trip ends near empty."""
    xi_ref, share = 40.0, 0.15
    k = share * ocv(SOC_REF) ** 2 / (1 - share)
    learn = account()
    discharge(learn, xi_ref, k, 0.9, 0.0)         # a previous trip teaches the share
    learn.update()
    truth_m, drawn = discharge(account(), xi_ref, k, 0.2, 0.0)
    predicted_m = drawn * learn.factor(0.2, 0.0) / xi_ref
    chemical_m = drawn / xi_ref
    assert predicted_m == pytest.approx(truth_m, rel=1e-3)
    assert chemical_m > 1.005 * truth_m           # what the loop used to believe


def test_factor_direction_and_order():
    acct = account(soc_ref=0.5)
    for _ in range(10):
        acct.measure(1000.0, 100.0, 0.5)
    acct.update()
    assert acct.factor(0.2, 0.0) < 1.0 < acct.factor(1.0, 0.8)   # a Ws near empty buys less distance
    assert acct.factor(0.0, 0.2) == acct.factor(0.2, 0.0)
    assert acct.factor(0.3, 0.3) == pytest.approx(acct.weight(0.3))


def test_regeneration_and_an_implausible_share_are_bounded():
    acct = account()
    acct.measure(-500.0, 20.0, 0.1)        # a braking step alone: no positive draw, share unchanged
    assert acct.update() == 0.0
    acct.measure(1000.0, 900.0, 0.1)       # losses of 90 % of the draw: clipped
    assert acct.update() == 0.5


@pytest.mark.parametrize("kw, match", [
    ({"ocv_soc": [0.0, 0.5, 0.4], "ocv_volts": [60.0, 70.0, 80.0]}, "ascending"),
    ({"ocv_soc": [0.0, 1.0], "ocv_volts": [0.0, 80.0]}, "positive volts"),
    ({"soc_min": 1.0}, "soc_min"),
    ({"soc_ref": 1.5}, "soc_ref"),
])
def test_invalid_account_refused(kw, match):
    args = {"ocv_soc": OCV.soc, "ocv_volts": OCV.volts, "soc_ref": 0.1, "soc_min": 0.0} | kw
    with pytest.raises(InputError, match=match):
        EnergyAccount(args.pop("ocv_soc"), args.pop("ocv_volts"), **args)
