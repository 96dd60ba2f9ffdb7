"""How `identify` steps from one estimate to the next: the fit methods, as strategy objects.

Each method turns the residuals r and their Jacobian J at the current estimate into a step
through an optax chain, and says whether a trial that does not lower the loss is kept.
`LevenbergMarquardt` (the default) solves the damped Gauss-Newton equations and rejects an
uphill trial, raising its damping; `Adam` follows the exact gradient 2 J^T r with optax's Adam
and keeps every trial: plain gradient descent, for comparison (it needs several times more
iterations). `IdentifyOptions(method=...)` takes either, or their names "lm" and "adam".
"""

from __future__ import annotations

import abc

import equinox as eqx
import numpy as np
import optax

# Levenberg-Marquardt's damping scale is never below this share of the largest diagonal entry
# of J^T J (as MINPACK's lmder keeps its scale from falling to zero, More 1978).
DAMPING_SCALE_FLOOR = 1e-6


class AbstractFitMethod(eqx.Module):
    """A fit method: the step from (J, r), and what it keeps between iterations (its state)."""

    @abc.abstractmethod
    def optimiser(self, max_iterations: int) -> optax.GradientTransformation:
        """The optax chain that turns `direction`'s output into the step."""

    @abc.abstractmethod
    def init(self):
        """The method's state before the first iteration."""

    @abc.abstractmethod
    def direction(self, jacobian: np.ndarray, residuals: np.ndarray, state) -> np.ndarray:
        """What the optimiser is fed at an estimate with these residuals and Jacobian."""

    def keeps(self, new_loss: float, loss: float) -> bool:
        """Whether a trial of loss `new_loss` replaces the estimate of loss `loss`."""
        return True

    def accepted(self, state):
        """The state after a kept trial."""
        return state

    def rejected(self, state) -> tuple[object, bool]:
        """The state after a rejected trial, and whether the fit stops there."""
        return state, False


class LevenbergMarquardt(AbstractFitMethod):
    """Levenberg-Marquardt: the damped Gauss-Newton step (J^T J + damping diag(J^T J)) du = J^T r,
    clipped to `trust_radius` in the unconstrained parameters and scaled by `step_scale`.

    A trial that does not lower the loss is rejected and the damping multiplied by `increase`
    (a shorter, more gradient-like step); one that does is kept and the damping divided by
    `decrease`, down to `min_damping`. The fit stops once the damping exceeds `max_damping`.

    Attributes:
        initial_damping: the damping of the first step (relative to diag(J^T J)).
        increase, decrease: the damping's factors after a rejected and a kept trial.
        max_damping, min_damping: where the fit gives up, and the damping's floor.
        regularisation: added to J^T J's diagonal (absolute) so that the solve never fails.
        step_scale: the step's scale (1: the Gauss-Newton step itself).
        trust_radius: the largest step (global norm) in the unconstrained parameters.
    """

    initial_damping: float = 1e-2
    increase: float = 4.0
    max_damping: float = 1e6
    decrease: float = 3.0
    min_damping: float = 1e-6
    regularisation: float = 1e-12
    step_scale: float = 1.0
    trust_radius: float = 1.0

    def optimiser(self, max_iterations: int) -> optax.GradientTransformation:
        return optax.chain(
            optax.clip_by_global_norm(self.trust_radius), optax.scale(-self.step_scale)
        )

    def init(self) -> float:
        return self.initial_damping

    def direction(self, jacobian, residuals, state):
        jtj = jacobian.T @ jacobian
        # The damping's scale per parameter: diag(J^T J), floored at `DAMPING_SCALE_FLOOR` of
        # its largest entry. A parameter the residuals barely see (a sigmoid near its box's
        # edge) would otherwise keep a step of its gradient over `regularisation` at any
        # damping, and the global clip (`trust_radius`) would shrink every other
        # parameter's step to nothing (measured: a joint fit whose d_r sat at the box's
        # edge in 11 recordings rejected every trial).
        scale = np.diag(jtj)
        scale = np.maximum(scale, DAMPING_SCALE_FLOOR * np.max(scale))
        damped = jtj + state * np.diag(scale) + self.regularisation * np.eye(jtj.shape[0])
        return np.linalg.solve(damped, jacobian.T @ residuals)

    def keeps(self, new_loss, loss):
        return new_loss < loss

    def accepted(self, state):
        return max(state / self.decrease, self.min_damping)

    def rejected(self, state):
        state = state * self.increase
        return state, state > self.max_damping


class Adam(AbstractFitMethod):
    """Gradient descent with optax's Adam on the exact gradient 2 J^T r, its learning rate
    decaying from `learning_rate` to zero over the iteration budget (cosine schedule), the
    gradient clipped to `trust_radius` (global norm). Every trial is kept.

    Attributes:
        learning_rate: the peak learning rate (unconstrained parameters per unit gradient).
        trust_radius: the largest gradient (global norm) fed to Adam.
    """

    learning_rate: float = 0.1
    trust_radius: float = 1.0

    def optimiser(self, max_iterations: int) -> optax.GradientTransformation:
        schedule = optax.cosine_decay_schedule(self.learning_rate, max_iterations)
        return optax.chain(optax.clip_by_global_norm(self.trust_radius), optax.adam(schedule))

    def init(self) -> None:
        return None

    def direction(self, jacobian, residuals, state):
        return 2.0 * jacobian.T @ residuals


FIT_METHODS = {"lm": LevenbergMarquardt, "adam": Adam}
"""The fit methods by name, as `IdentifyOptions(method=...)` accepts them."""


def fit_method(method: str | AbstractFitMethod) -> AbstractFitMethod:
    """The fit method named "lm" or "adam" (with its default settings), or `method` itself."""
    if isinstance(method, AbstractFitMethod):
        return method
    if isinstance(method, str) and method in FIT_METHODS:
        return FIT_METHODS[method]()
    raise ValueError(f"method must be one of {', '.join(map(repr, FIT_METHODS))}, got {method!r}")
