"""Seeds reserved for reporting.

Seeds 1000-1999 draw the frames whose figures are reported (README, docs). A
tuning run (any run that may change an option, a threshold or the code in
response to what it prints) must never see them, so every generator in this
package refuses them unless the caller says it is a reporting run, and a
reporting run refuses option overrides (bench.run_bench). Tuning uses any other
seed, by convention 0-999.
"""

from __future__ import annotations

REPORT_SEEDS = range(1000, 2000)
DEFAULT_REPORT_SEED = 1000


class ReservedSeedError(ValueError):
    """A tuning run asked for a seed reserved for reporting."""


def check_seed(seed: int, report: bool) -> int:
    """Returns seed when this kind of run may use it; raises ReservedSeedError
    (a ValueError) for a reserved seed outside a reporting run, and ValueError
    for a reporting run on a seed that is not reserved."""
    seed = int(seed)
    reserved = seed in REPORT_SEEDS
    if reserved and not report:
        raise ReservedSeedError(
            f"seed {seed} is reserved for reporting (seeds {REPORT_SEEDS.start}-"
            f"{REPORT_SEEDS.stop - 1}); tuning runs use other seeds, reports pass --report"
        )
    if report and not reserved:
        raise ValueError(
            f"a reporting run uses a reserved seed ({REPORT_SEEDS.start}-"
            f"{REPORT_SEEDS.stop - 1}), got {seed}"
        )
    return seed
