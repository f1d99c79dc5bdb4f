"""The enumerated outcomes of a solve: the MPC call's and the QP solver's.

Control flow and tests compare members, never message texts; each member says what it
means and what to do about it (as Diffrax's ``RESULTS`` and acados' documented status codes
do).
"""

from __future__ import annotations

import enum

__all__ = ["Status", "HpipmStatus"]


class Status(enum.StrEnum):
    """The outcome of one :meth:`~hypermpc.mpc.MPCSolver.solve` call.

    A ``str`` enumeration: ``status == "success"`` holds for ``Status.SUCCESS``, so results
    files and logs keep the plain names.
    """

    SUCCESS = "success"
    ITERATION_LIMIT = "iteration_limit"
    INFEASIBLE = "infeasible"
    NON_FINITE = "non_finite"
    SOLVER_FAILURE = "solver_failure"
    OVER_BUDGET = "over_budget"

    @property
    def advice(self) -> str:
        """What the status means for the caller and what to try."""
        return _ADVICE[self]


_ADVICE = {
    Status.SUCCESS: "the returned plan is a new solution",
    Status.ITERATION_LIMIT: "the SQP or IPOPT did not converge within max_iter; the warm "
                            "start is returned: raise max_iter or use method='rti'",
    Status.INFEASIBLE: "IPOPT found the problem locally infeasible; the warm start is "
                       "returned: check the bounds against x0, or soften them (soft_states)",
    Status.NON_FINITE: "NaN or inf in the model, cost, derivatives or step; the warm start is "
                       "returned: check θ, x0 and the model's ranges",
    Status.SOLVER_FAILURE: "the QP/NLP solver failed (its words in the message, the KKT "
                           "residual in kkt_residual); the warm start is returned: keep the "
                           "retry on, or accept near-converged steps with qp_accept_tol",
    Status.OVER_BUDGET: "the QP stopped at qp_budget iterations; its iterate is the plan and "
                        "the call counts as failed: raise qp_budget if this is frequent",
}


class HpipmStatus(enum.IntEnum):
    """HPIPM's ``hpipm_status`` codes, as its interior-point solver returns them."""

    SUCCESS = 0
    MAX_ITER = 1
    MIN_STEP = 2
    NAN_SOL = 3
    INCONS_EQ = 4

    @property
    def description(self) -> str:
        return _HPIPM_WORDS[self]

    @classmethod
    def of(cls, code) -> HpipmStatus | None:
        """The member for ``code``, or None for a code HPIPM does not document."""
        try:
            return cls(int(code))
        except (TypeError, ValueError):
            return None


_HPIPM_WORDS = {HpipmStatus.SUCCESS: "solved",
                HpipmStatus.MAX_ITER: "maximum number of iterations reached",
                HpipmStatus.MIN_STEP: "minimum step length reached",
                HpipmStatus.NAN_SOL: "NaN in the computations",
                HpipmStatus.INCONS_EQ: "inconsistent equality constraints"}
