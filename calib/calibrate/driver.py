"""``calibrate``: a ``Search`` advanced batch by batch from checked ``Settings``, the result and its files."""
from __future__ import annotations

from .result import CalibrationResult, write_outputs
from .search import Search
from .settings import Settings


def calibrate(settings: Settings) -> CalibrationResult:
    """Sequential GP calibration of F_max to the target within ``tol`` (see the package docstring), by the
    ``settings`` of `calib.calibrate.settings.build`. Progress goes to the ``calib.calibrate`` logger at INFO; the
    files go to OUT/calibrate/ unless ``settings.out`` is None.

    ``one_packing`` runs every point on the first seed's packing only, as the paper calibrated on fixed straw models:
    the response is then deterministic, a replicate would repeat a run, so none is made, and it stops at the first
    run within ``tol`` (that run *is* the answer on this packing; the packing-to-packing scatter is not in the
    uncertainty). A replicate at an already-run point otherwise takes a seed not yet used there (seed + 1000 k
    beyond the list); ``fresh_seeds`` gives the GP the packing scatter of the population, not of the campaign's few
    packings."""
    search = Search(settings, settings.simulator())
    search.run(search.start())
    while not search.update():
        search.run(search.propose())
    res = search.result()
    if settings.out is not None:
        write_outputs(res, settings.camp, settings.out)
    return res
