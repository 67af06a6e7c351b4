"""The main job's CPU default until training lands: a short MJX physics demo that prints what it did."""

from __future__ import annotations

import time

import jax
import numpy as np

from catwalk_jax import model as go1
from catwalk_jax import physics


def main() -> None:
    spec = go1.HFieldSpec.centered(nrow=64, ncol=64, cell_size=0.05)
    mj_model, mjx_model = go1.build(spec)
    print(f"Go1: {mj_model.nbody - 1} bodies, {mj_model.nu} motors, "
          f"mass {float(np.sum(mj_model.body_mass)):.2f} kg, heightfield {spec.nrow}x{spec.ncol}")
    hold = jax.jit(physics.make_pd_hold(mjx_model, num_steps=500))
    start = physics.home_data(mj_model, mjx_model, z_offset=0.005)
    t0 = time.perf_counter()
    data, (trunk_z, trunk_xy) = jax.block_until_ready(hold(start))
    print(f"compiled and simulated 2.0 s of PD hold in {time.perf_counter() - t0:.1f} s on "
          f"{jax.default_backend()}")
    z = np.asarray(trunk_z)
    print(f"trunk height: start {z[0]:.3f} m, settled {z[250:].mean():.3f} m "
          f"(range {np.ptp(z[250:]) * 1000:.1f} mm over the last second)")


if __name__ == "__main__":
    main()
