"""The project's tolerances in one table: acceptance rules the front door, the harness and the
tests share. Solver-internal stopping tolerances are options of each solver (its ``defaults``).

=====================  =======  =================================================================
name                   value    meaning
=====================  =======  =================================================================
FEASIBILITY_RTOL       1e-6     largest ``problem.max_violation(x)`` (violation over each
                                constraint's scale, :mod:`constrained_tma.constraints`) of a
                                successful Result
ON_BOUND_RTOL          1e-6     a constraint counts as active (on a bound) within this fraction
                                of its scale
DIVERGED_RANGE_FACTOR  1e3      an estimate whose range at t = 0 (from the middle sensor) exceeds
                                this many times that of the Problem's initial fix (and 1 L) has
                                run away: the front door gives it status DIVERGED, whatever the
                                solver said (a wavefront-curvature fix is never 1000 times short)
=====================  =======  =================================================================
"""

FEASIBILITY_RTOL = 1e-6
ON_BOUND_RTOL = 1e-6
DIVERGED_RANGE_FACTOR = 1e3
