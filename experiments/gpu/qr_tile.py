"""The eight-point F's 24 × 9 Householder R as one Pallas kernel per tile of trials, timed against XLA.

    python experiments/gpu/qr_tile.py MODE [ARGS]      # one mode per process (run each under `timeout`)

      xla                 jax.vmap of the reference, jvs.vision.nullspace.householder_r
      tile BLK WARPS      one Triton program per BLK trials, the 24 × 9 matrices zero-padded to a
                          (32, 16, BLK) batch-minor tile, the nine reflectors a lax.fori_loop with the
                          tile as its carry (about 60 operations in the loop body)
      lanes K             jvs.geometry.lanes.householder_r_lanes of a 24 × K matrix as one straight-line
                          Triton kernel (one trial per thread; its size grows with K²)
      xla_null            jax.vmap of jvs.vision.nullspace.smallest_right_singular_vector (24 × 9)
      ir                  the lines of Triton IR of the tile QR, the tile null vector, the lane
                          kernel of the same null vector and the tile Gram eigenvector, lowered for
                          CUDA (on any machine)
      null BLK WARPS      the whole null vector in one tile kernel (jvs.geometry.tiles), step for step
                          the reference: the QR above, back substitution, 8 squarings of X Xᵀ, the
                          last step and the sign, every loop a lax.fori_loop over the tile
      xla_gram            jax.vmap of H∞'s DLT eigenvector, linalg.smallest_eigvec_psd(linalg.gram(D)),
                          on the loop's 18 × 9 designs (six vanishing points)
      gram BLK WARPS      the same in one tile kernel (jvs.geometry.tiles.gram_smallest_eigvec): the
                          Gram, the shifted Gauss–Jordan inverse, 5 squarings, the largest column
      triton [LIMIT]      every kernel above (the tile QR, the tile null vector at BLK 8, 16, 32, the
                          tile Gram eigenvector at 16, 32, the lane null vector and the lane Gram
                          eigenvector) lowered for CUDA and compiled by the `triton` package's own
                          compiler to an sm_90a cubin, on any machine (pip install triton; no GPU):
                          Triton's compile time (its cache off), PTX lines, registers and spills
                          (ptxas -v), each compile in its own process under LIMIT seconds (default 300)

Each prints the time to lower, to compile, the first call and the fastest of 5 calls at batch
262,144 (1024 on a CPU, where the tile modes run in Pallas' interpreter), with the device and
the largest error on 64 trials: of |R| against ``numpy.linalg.qr`` (row signs of R are free), or
``1 − |⟨v, v_np⟩|`` against float64's SVD (of D: the Gram's eigenvector too). On the 2-core CPU (interpreter) the null-vector
kernel agrees with the XLA reference to 3.6e-7 on near-rank-8 designs.

Why: under XLA's GPU backend every reflector of the batched QR is a kernel that reads and writes
every trial's 24 × 9 matrix from device memory (BENCHMARKS.md, "GPU profile of the closed loop");
the straight-line lane kernel compiles for minutes ("Lane kernels"). A loop over a tensor carry
keeps the program small whatever the matrix size, and the tile keeps the trials' matrices on chip.
Pallas' Triton lowering needs power-of-two block sizes and adds no bounds masks, hence the padding
in XLA.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import pallas as pl

from jvs.geometry import tiles

ROWS, COLS = 24, 9  # the eight-point design: 24 rows (3 per correspondence pair of 8) × 9
GRAM_ROWS = 18  # H∞'s DLT design in the loop: 3 rows per vanishing point, 6 of them
TILE_ROWS, TILE_COLS = 32, 16  # padded to powers of two


def _tile_kernel(a_ref, o_ref):
    """Householder QR of every trial of a (32, 16, BLK) tile in place: R in ``[:9, :9]``."""
    ri = jax.lax.broadcasted_iota(jnp.int32, (TILE_ROWS, 1, 1), 0)
    ci = jax.lax.broadcasted_iota(jnp.int32, (1, TILE_COLS, 1), 1)
    o_ref[...] = jax.lax.fori_loop(0, COLS, functools.partial(tiles.reflect, ri=ri, ci=ci), a_ref[...])


def householder_r_tile(d: jax.Array, blk: int = 16, num_warps: int = 4, interpret: bool = False) -> jax.Array:
    """(B, 9, 9) R of the (B, 24, 9) ``d`` (B a multiple of ``blk``), one Pallas program per ``blk`` trials."""
    b = d.shape[0]
    if b % blk:
        raise ValueError(f"the batch {b} must be a multiple of blk={blk}")
    tile = tiles.to_tile(d, blk)  # (32, 16, B)
    spec = pl.BlockSpec((TILE_ROWS, TILE_COLS, blk), lambda i: (0, 0, i))
    out = pl.pallas_call(
        _tile_kernel,
        out_shape=jax.ShapeDtypeStruct(tile.shape, tile.dtype),
        grid=(b // blk,),
        in_specs=[spec],
        out_specs=spec,
        interpret=interpret,
        **tiles.triton_params(num_warps, interpret),
    )(tile)
    return jnp.triu(jnp.transpose(out[:COLS, :COLS], (2, 0, 1)))


def _lanes_r(d: jax.Array, k: int) -> jax.Array:
    """R of (B, 24, k) through the straight-line lane kernel (:func:`jvs.geometry.lanes.batched`)."""
    from jvs.geometry import lanes

    def fn(flat):
        r = lanes.householder_r_lanes([flat[i * k : (i + 1) * k] for i in range(ROWS)])
        return [e for row in r for e in row]

    out = lanes.batched(fn, d.reshape(d.shape[0], ROWS * k), k * k)
    return out.reshape(d.shape[0], k, k)


def _triton_ir(fn, shape) -> str:
    """The Triton IR (text) of the one Pallas kernel ``fn`` lowers to for CUDA, from the
    bytecode that Pallas stores in the custom call's ``ir`` attribute."""
    from jax._src.interpreters import mlir
    from jax._src.lib.mlir import ir
    from jax._src.lib.triton import dialect as tt_dialect

    lowered = jax.jit(fn).trace(jnp.zeros(shape, jnp.float32)).lower(lowering_platforms=("cuda",))
    calls = []

    def walk(op):
        for region in op.regions:
            for block in region.blocks:
                for child in block.operations:
                    if child.operation.name == "stablehlo.custom_call" and "mhlo.backend_config" in child.attributes:
                        calls.append(child)
                    walk(child.operation)

    module = lowered.compiler_ir("stablehlo")
    assert module is not None
    walk(module.operation)
    (call,) = calls
    data = ir.StringAttr(ir.DictAttr(call.attributes["mhlo.backend_config"])["ir"]).value_bytes
    ctx = mlir.make_ir_context()
    tt_dialect.register_dialect(ctx)
    with ctx:
        return str(ir.Module.parse(data).operation.get_asm(enable_debug_info=False))


def _lane_kernel(n_rows: int, algorithm):
    """A (B, 24, 9) batch's first ``n_rows`` rows through ``algorithm`` (an (n_rows, 9) matrix of
    lanes → 9 lanes) as one straight-line lane kernel (:func:`jvs.geometry.lanes.batched`)."""
    from jvs.geometry import lanes

    def fn(d):
        d = d[:, :n_rows]
        return lanes.batched(
            lambda flat: algorithm(lanes.unflatten(flat, (n_rows, COLS))),
            d.reshape(d.shape[0], n_rows * COLS),
            COLS,
            interpret=False,
        )

    return fn


def _lane_null(m):
    from jvs.geometry import lanes

    return lanes.smallest_right_singular_vector_lanes(m, 8, 1.19e-7)


def ir_lines() -> None:
    """Print the lines of Triton IR (:func:`_triton_ir`) of the tile QR, the tile null vector,
    the lane kernel of the same null vector and the tile Gram eigenvector, lowered for CUDA
    (any machine)."""
    for name, fn in (
        ("tile QR", householder_r_tile),
        ("tile null vector", lambda d: tiles.smallest_right_singular_vector(d, 8)),
        ("lane null vector", _lane_kernel(ROWS, _lane_null)),
        ("tile Gram eigenvector", lambda d: tiles.gram_smallest_eigvec(d[:, :GRAM_ROWS], 5, 3e-7)),
    ):
        ir = _triton_ir(fn, (1024, ROWS, COLS))
        print(f"{name}: {len(ir.splitlines())} lines of Triton IR, {ir.count('scf.for')} loops", flush=True)


#: compiles one .ttir file with the triton package (argv: path, warps) and runs ptxas -v on its PTX
_TRITON_COMPILE = r"""
import os, subprocess, sys, time
import triton
from triton.backends.compiler import GPUTarget
path, warps = sys.argv[1], int(sys.argv[2])
t = time.perf_counter()
k = triton.compile(path, target=GPUTarget("cuda", 90, 32), options={"num_warps": warps, "num_stages": 1})
dt = time.perf_counter() - t
ptx = k.asm["ptx"]
with open(path + ".ptx", "w") as f:
    f.write(ptx)
info = "ptxas -v failed"
bin_dir = os.path.join(os.path.dirname(triton.__file__), "backends", "nvidia", "bin")
for exe in ("ptxas-blackwell", "ptxas"):  # the newest first: the PTX may be newer than the older one reads
    r = subprocess.run([os.path.join(bin_dir, exe), "-arch=sm_90a", "-v", path + ".ptx", "-o", os.devnull],
                       capture_output=True, text=True)
    if r.returncode == 0:
        used = [l.split("info")[-1].strip(" :") for l in r.stderr.splitlines() if "Used" in l]
        spill = [l.strip() for l in r.stderr.splitlines() if "spill" in l]
        info = "; ".join(used + spill)
        break
print(f"compile {dt:.1f} s, {len(ptx.splitlines())} lines of PTX, {info} [triton {triton.__version__}]")
"""


def triton_compiles(limit_s: float) -> None:
    """Print Triton's compile time, registers and spills of every kernel (the ``triton`` mode)."""
    import os
    import subprocess
    import tempfile

    from jvs.geometry import lanes

    lane_gram = _lane_kernel(GRAM_ROWS, lambda m: lanes.smallest_eigvec_psd_lanes(lanes.gram_lanes(m), 5, 3e-7))
    cases = [
        ("tile QR, BLK 16", lambda d: householder_r_tile(d, 16), 4),
        *[
            (
                f"tile null vector, BLK {b}",
                functools.partial(tiles.smallest_right_singular_vector, squarings=8, blk=b),
                w,
            )
            for b, w in ((8, 4), (16, 4), (32, 8))
        ],
        *[
            (
                f"tile Gram eigenvector, BLK {b}",
                lambda d, b=b: tiles.gram_smallest_eigvec(d[:, :GRAM_ROWS], 5, 3e-7, b),
                w,
            )
            for b, w in ((16, 4), (32, 8))
        ],
        (f"lane null vector, {lanes.BLOCK} per program", _lane_kernel(ROWS, _lane_null), lanes.BLOCK // 32),
        (f"lane Gram eigenvector, {lanes.BLOCK} per program", lane_gram, lanes.BLOCK // 32),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, fn, warps) in enumerate(cases):
            path = os.path.join(tmp, f"k{i}.ttir")
            with open(path, "w") as f:
                f.write(_triton_ir(fn, (1024, ROWS, COLS)))
            try:
                env = dict(os.environ, TRITON_CACHE_DIR=os.path.join(tmp, f"cache{i}"), TRITON_DEFAULT_FP_FUSION="1")
                r = subprocess.run(
                    [sys.executable, "-c", _TRITON_COMPILE, path, str(warps)],
                    env=env,
                    capture_output=True,
                    text=True,
                    timeout=limit_s,
                )
                what = r.stdout.strip() if r.returncode == 0 else f"failed: {r.stderr.strip().splitlines()[-1:]}"
            except subprocess.TimeoutExpired:
                what = f"not compiled within {limit_s:.0f} s"
            print(f"{name} ({warps} warps): {what}", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=("xla", "tile", "lanes", "xla_null", "null", "xla_gram", "gram", "ir", "triton"))
    p.add_argument("args", type=int, nargs="*", help="BLK WARPS (tile, null, gram), K (lanes) or LIMIT (triton)")
    parsed = p.parse_args()
    mode, args = parsed.mode, parsed.args
    if mode == "ir":
        return ir_lines()
    if mode == "triton":
        return triton_compiles(args[0] if args else 300)
    gpu = jax.default_backend() == "gpu"
    batch = 262144 if gpu else 1024
    k = args[0] if mode == "lanes" and args else COLS
    rows = GRAM_ROWS if mode.endswith("gram") else ROWS
    d = jax.random.normal(jax.random.PRNGKey(0), (batch, rows, k), jnp.float32)
    from jvs.geometry import linalg
    from jvs.vision import nullspace

    blk, warps = (args[0] if args else 16), (args[1] if len(args) > 1 else 4)
    if mode == "xla":
        fn = jax.vmap(nullspace.householder_r)
    elif mode == "tile":
        fn = lambda x: householder_r_tile(x, blk=blk, num_warps=warps, interpret=not gpu)  # noqa: E731
    elif mode == "lanes":
        fn = lambda x: _lanes_r(x, k)  # noqa: E731
    elif mode == "xla_null":
        fn = jax.vmap(nullspace.smallest_right_singular_vector)
    elif mode == "null":
        fn = lambda x: tiles.smallest_right_singular_vector(x, 8, blk, warps, interpret=not gpu)  # noqa: E731
    elif mode == "xla_gram":
        fn = jax.vmap(lambda x: linalg.smallest_eigvec_psd(linalg.gram(x)))
    else:  # gram
        fn = lambda x: tiles.gram_smallest_eigvec(x, 5, 3e-7, blk, warps, interpret=not gpu)  # noqa: E731
    jf = jax.jit(fn)
    t0 = time.perf_counter()
    lowered = jf.lower(d)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    r = jax.block_until_ready(compiled(d))
    t3 = time.perf_counter()
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter()
        jax.block_until_ready(compiled(d))
        best = min(best, time.perf_counter() - t)
    if mode.endswith("null") or mode.endswith("gram"):  # the sign-free error against float64's SVD
        v64 = np.linalg.svd(np.asarray(d[:64], np.float64))[2][:, -1]
        err, what = float(np.max(1 - np.abs(np.sum(np.asarray(r[:64], np.float64) * v64, axis=1)))), "1 − |⟨v, v_np⟩|"
    else:
        ref = np.linalg.qr(np.asarray(d[:64], np.float64), mode="r")
        err, what = float(np.max(np.abs(np.abs(np.asarray(r[:64], np.float64)) - np.abs(ref)))), "||R| − |R_np||"
    print(
        f"{' '.join(sys.argv[1:])}: lower {t1 - t0:.1f} s, compile {t2 - t1:.1f} s, first call {t3 - t2:.2f} s, "
        f"best {best * 1e3:.3f} ms ({batch / best:.3e} per s), max {what} {err:.1e} "
        f"[{jax.devices()[0].device_kind}, JAX {jax.__version__}]",
        flush=True,
    )


if __name__ == "__main__":
    main()
