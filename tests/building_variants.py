"""Buildings other than the paper's, as overrides of the ``building.*`` keys of the shipped
parameter file (sil_common/config/sil_params.yaml; read by sil_common.model)."""

import numpy as np
from scipy.linalg import eigh


def shear_frame(story_stiffness_N_per_m, story_mass_kg, damper_stories,
                damping_ratios=(0.02, 0.05)):
    """``building.*`` overrides of an n-story shear frame with m dampers.

    Story i has stiffness k_i between floors i-1 and i (K tridiagonal, as in eq. 3);
    damping is Rayleigh, C = a M + b K, with ``damping_ratios`` at the first and the last
    mode (the paper's building has 4-5 %). ``damper_stories`` (1-based, one per damper):
    a damper in story s pushes floor s down and floor s-1 up (the paper's L_u columns,
    -1 at row s, +1 at row s-1).
    """
    k = np.asarray(story_stiffness_N_per_m, float)
    n = k.size
    stiffness = np.diag(k + np.append(k[1:], 0.0)) - np.diag(k[1:], 1) - np.diag(k[1:], -1)
    mass = np.diag(np.asarray(story_mass_kg, float))
    omega = np.sqrt(eigh(stiffness, mass, eigvals_only=True))
    first, last = omega[0], omega[-1]
    a, b = np.linalg.solve([[0.5 / first, 0.5 * first], [0.5 / last, 0.5 * last]],
                           damping_ratios)
    location = np.zeros((n, len(damper_stories)))
    for column, story in enumerate(damper_stories):
        location[story - 1, column] = -1.0
        if story >= 2:
            location[story - 2, column] = 1.0
    return {'building.story_mass_kg': np.diag(mass).tolist(),
            'building.stiffness_N_per_m': stiffness.ravel().tolist(),
            'building.damping_N_s_per_m': (a * mass + b * stiffness).ravel().tolist(),
            'building.damper_location': location.ravel().tolist()}


TWO_STORY = shear_frame([1.6e6, 1.6e6], [6e3, 6e3], damper_stories=[1, 2])
FIVE_STORY = shear_frame([2.0e6, 1.8e6, 1.6e6, 1.4e6, 1.2e6], [6e3] * 5,
                         damper_stories=[1, 3, 5])
