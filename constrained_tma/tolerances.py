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
=====================  =======  =================================================================
"""

FEASIBILITY_RTOL = 1e-6
ON_BOUND_RTOL = 1e-6
