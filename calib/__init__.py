"""calib: calibrate bonded-particle DEM models of crop straw being cut (LIGGGHTS + calib's parallel bond).

Importing calib fixes OpenBLAS's kernel (OPENBLAS_CORETYPE=Haswell where the CPU has AVX2 and FMA, unless the
variable is already set) before numpy loads it: the kernel sets the order of BLAS's sums, and a carved packing's
block, minimised over ~1700 L-BFGS steps, depends on it (on one AVX-512 machine: 1717 iterations with the Haswell
kernel, 1667 with SkylakeX, different blocks). The block's cache key records the kernel in use (calib.block).
"""
import os as _os

__version__ = "0.1.0"


def _fix_blas_kernel() -> None:
    if "OPENBLAS_CORETYPE" in _os.environ:
        return
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line.split(":", 1)[1].split() for line in f if line.startswith("flags")), [])
    except OSError:
        return
    if "avx2" in flags and "fma" in flags:
        _os.environ["OPENBLAS_CORETYPE"] = "Haswell"


_fix_blas_kernel()
