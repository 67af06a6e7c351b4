"""catwalk_jax: elegant, symmetric Go1 walking with terrain shaping, in JAX on MuJoCo MJX."""

__version__ = "0.1.0"
