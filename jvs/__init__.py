"""jvs: robust vision-based pose control (Taylor & Ostrowski), batched and differentiable in JAX.

On import, jvs asks for full-precision float32 matrix products unless the user has chosen a
precision (``jax_default_matmul_precision``): on GPUs the default lets XLA use TF32 (10-bit
mantissa), which is far too coarse for the eight-point and DLT Gram matrices. Measured on an
H100 (``experiments/gpu_precision_check.py``, 256 trials of a wide calibration distribution):
5.5 % of kinematic-plant trials converge with TF32 against 99.6 % with full precision (MJX arm:
3.5 % against 98.0 %). On a CPU the setting changes nothing.
"""

import jax as _jax

if _jax.config.jax_default_matmul_precision is None:
    _jax.config.update("jax_default_matmul_precision", "highest")
