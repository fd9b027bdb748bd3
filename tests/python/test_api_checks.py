"""Input checks of the component API: each bad input raises ValueError/KeyError naming its field.

Every case here used to end in a bare pybind11 TypeError, an AttributeError, an IndexError,
a NumPy error or a silently wrong result.
"""

from __future__ import annotations

import numpy as np
import pytest

import swarmfly as sf

I2 = np.eye(2)


# --------------------------------------------------------------- 1. one (2, 2) covariance


def _single_r_updates() -> list:
    bank = sf.NeighbourBank()
    bank.update_position(1, 0.0, [1.0, 2.0], I2)
    em = sf.EnhancedMrse()
    vm = sf.VelocityMrse()
    return [
        lambda R: bank.update_position(1, 0.1, [1.0, 2.0], R),
        lambda R: bank.update_velocity(1, 0.1, [1.0, 2.0], R),
        lambda R: em.update_position(0.1, [1.0, 2.0], R),
        lambda R: em.update_acceleration(0.1, [1.0, 2.0], R),
        lambda R: vm.update_velocity(0.1, [1.0, 2.0], R),
        lambda R: vm.update_acceleration(0.1, [1.0, 2.0], R),
    ]


@pytest.mark.parametrize("R", [I2[None], np.zeros((0, 2, 2)), np.tile(I2, (3, 1, 1))])
def test_single_covariance_must_be_2x2(R: np.ndarray) -> None:
    for update in _single_r_updates():
        with pytest.raises(ValueError, match=r"^R: must have shape \(2, 2\)"):
            update(R)
    # and a proper (2, 2) one is still applied
    for update in _single_r_updates():
        assert update(I2 * 0.5).status.name == "APPLIED"
