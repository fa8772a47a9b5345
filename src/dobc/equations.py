"""What every controller step shares (docs/equations.md §14, §17).

The equations of dobc's laws and observers are members — classes of per-joint functions,
one module each in `dobc.laws` and `dobc.observers` — and `dobc.members.compile` makes
a pair into one step. This module holds what those steps, a lockstep batch and the
simulators agree on: the step's verdicts (`OK`, `NOT_FINITE`, `BAD_SHAPE`), the bound on
an observer state (`STATE_BOUND`), and `lane_matrix`, by which compiled code reads a
lane's M_n, C_n, G_n where Pinocchio left them.
"""

from __future__ import annotations

#: A compiled step's verdicts.
OK, NOT_FINITE, BAD_SHAPE = 0, 1, 2

#: The largest |z| an observer state may reach [N·m]: a step whose next state would be
#: past it — inputs far outside any arm's range, such as 1e300 — is refused and the
#: state kept, rather than carried into every later step (its square stays finite).
STATE_BOUND = 1e150


def lane_matrix(addresses, j, which, n):  # pragma: no cover - compiled code only
    """In compiled code (`dobc._jit` gives its implementation): the n × n column-major
    matrix (n = 1: the vector) at address ``addresses[j, which]`` — lane j's M_n, C_n or
    G_n where Pinocchio left them in the lane's ``Data``."""
    raise NotImplementedError("lane_matrix exists in compiled code only")
