"""Extending softprio_qp from outside the package: a controller and an optimiser of your own.

Both are registered by decorator; the names then work everywhere a built-in name does
(``learn``, ``rollout``, the registries ``softprio list`` prints when this module is imported,
or an entry point, see the README).

Run it:  python examples/extend.py --generations 10
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import casadi as ca
import numpy as np

import softprio_qp as sp
from softprio_qp.controllers import Controller
from softprio_qp.controllers import register as register_controller
from softprio_qp.optimizers import Optimizer, Start, losses
from softprio_qp.optimizers import register as register_optimizer
from softprio_qp.symbolic import cholesky_solve


@register_controller("weighted-pinv")
class WeightedPseudoInverse(Controller):
    """Computed torque on the weighted least-squares acceleration of all tasks.

    ``qdd = argmin sum_i alpha_i |A_i qdd - b_i|^2 + mu |qdd|^2`` and ``u = M qdd + f``.
    """

    def __init__(self, mu: float = 1e-3) -> None:
        self.mu = mu

    def reset(self, robot: sp.Robot, tasks: Sequence[sp.Task], dt: float) -> None:
        self._eye = np.eye(robot.nv)

    def torques(self, kin: sp.Kinematics, terms, alpha: np.ndarray) -> np.ndarray:
        weight = alpha[terms.row_task]  # priority of each task row, (m,)
        hessian = terms.A.T @ (weight[:, None] * terms.A) + self.mu * self._eye
        qdd = np.linalg.solve(hessian, terms.A.T @ (weight * terms.b))
        return kin.inertia_times(qdd) + kin.bias  # [N.m]

    def symbolic_torques(self, skin, terms, alpha, params, qp):
        """The same law in CasADi: with it the casadi backend compiles this controller."""
        weight = ca.vertcat(*[alpha[int(i)] for i in terms.row_task])
        n = terms.A.shape[1]
        hessian = terms.A.T @ (ca.repmat(weight, 1, n) * terms.A) + self.mu * ca.SX.eye(n)
        qdd = cholesky_solve(hessian, terms.A.T @ (weight * terms.b))
        return skin.inertia_times(qdd) + skin.bias  # [N.m]

    def options(self) -> dict[str, float]:
        return {"mu": self.mu}


@register_optimizer("one-plus-one")
class OnePlusOneES(Optimizer):
    """The (1+1)-ES with the 1/5th success rule: one candidate per generation."""

    def __init__(self, start: Start) -> None:
        self._rng = np.random.default_rng(start.seed)
        self._parent, self._parent_loss = np.asarray(start.x0, dtype=float), np.inf
        self._sigma = float(start.sigma0)

    @property
    def popsize(self) -> int:
        return 1

    def ask(self) -> list[np.ndarray]:
        return [self._parent + self._sigma * self._rng.standard_normal(self._parent.size)]

    def tell(self, candidates: Sequence[np.ndarray], evaluations: Sequence[sp.Evaluation]) -> None:
        [loss] = losses(evaluations)  # -fitness
        success = loss <= self._parent_loss
        if success:
            self._parent, self._parent_loss = np.array(candidates[0]), loss
        self._sigma *= np.exp((float(success) - 0.2) / 2.0)  # 1/5th success rule

    @property
    def best(self) -> tuple[np.ndarray, float]:
        return self._parent, self._parent_loss


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=10)
    parser.add_argument("--horizon", type=float, default=20.0, help="[s]")
    args = parser.parse_args()
    scenario = sp.scenarios.make("jaco-wall").with_horizon(args.horizon)
    mine = sp.learn(scenario, "weighted-pinv", generations=args.generations, seed=0, init="random")
    print(f"weighted-pinv + cmaes: fitness {mine.fitness:.4f} (feasible {mine.feasible}, {mine.reason})")
    if not mine.feasible:
        # -1 is the paper's score of any infeasible rollout, not a crash: say what held it back
        depth = -mine.margins.get("collision", 0.0) * 100
        print(
            f"  no feasible profile in {mine.generations} generations: the best one still ends in "
            f"{mine.reason}"
            + (f" ({depth:.1f} cm into an obstacle)" if mine.reason == "collision" else "")
            + "; learning longer or from another start may find a feasible one"
        )
    es = sp.learn(scenario, "uf", optimizer="one-plus-one", generations=args.generations, seed=0)
    print(f"uf + one-plus-one: fitness {es.fitness:.4f} from {es.initial_fitness:.4f} ({es.evaluations} rollouts)")


if __name__ == "__main__":
    main()
