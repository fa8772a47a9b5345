"""The controller of a member law and observer: a `dobc.Controller` like the built-ins.

Its real-loop `step` is the pair's step (`dobc.members.compile`); its continuous-time
pieces (`Controller.torque`, `state_derivative`, for `dobc.simulate`'s continuous mode)
call the same functions on whole vectors (`dobc.members._vectors`; without ``dt``: a
function that reads it runs sampled only). The observer is wrapped as a
`dobc.observers.MemberObserver`, so whatever reads a controller's observer — its gain,
its state size, its estimate — reads a member's the same way.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from ..controllers import Controller, _check_robot
from ..errors import InvalidParameterError
from ..observers import MemberObserver, Observer
from ..observers._base import _gains_text
from .law import Law, ObserverLaw

if TYPE_CHECKING:
    from ..robot import RobotModel

__all__ = ["MemberController", "MemberObserver"]


class MemberController(Controller):
    """The controller of a member `Law` with gains ``gains`` and an optional
    `ObserverLaw` instance (`Law.controller` builds it)."""

    def __init__(
        self,
        robot: RobotModel,
        law: type[Law],
        gains: Mapping[str, object],
        observer: ObserverLaw | Observer | None = None,
        *,
        torque_limit: float | np.ndarray | None = None,
    ) -> None:
        _check_robot(robot, f"{law.__name__}.controller")
        if not (isinstance(law, type) and issubclass(law, Law)):
            raise InvalidParameterError(f"law must be a dobc.Law subclass, got {law!r:.60}")
        if observer is not None and not isinstance(observer, ObserverLaw | Observer):
            raise InvalidParameterError(
                f"{law.__name__}.controller: observer must be a dobc.ObserverLaw instance, an"
                f" Observer, or None, got {observer!r:.60}"
            )
        law.spec()
        self.law_class = law
        self.name = law.name
        self.gains = law.resolve_gains(robot, gains)
        obs = MemberObserver(robot, observer) if isinstance(observer, ObserverLaw) else observer
        if obs is not None and obs.nv != robot.nv:
            raise InvalidParameterError(
                f"{law.__name__}.controller: the observer is built for nv = {obs.nv}, the robot"
                f" {robot.name!r} has nv = {robot.nv}"
            )
        super().__init__(robot, obs, torque_limit=torque_limit)

    def __repr__(self) -> str:
        parts = [f"robot={self.robot.name!r}", f"nv={self.nv}"]
        parts += [f"{g}={_gains_text(v)}" for g, v in self.gains.items()]
        parts.append(
            f"observer={self.observer!r}" if self.observer is not None else "observer=None"
        )
        return f"{self.law_class.__name__}.controller({', '.join(parts)})"

    def member_law(self) -> tuple[type[Law], dict[str, np.ndarray]]:
        return self.law_class, self.gains

    def law(self, dyn, v, v_d, a_d, E, Edot):  # type: ignore[override]
        from ..controllers import _member_torque

        return _member_torque(self, dyn, v, v_d, a_d, E, Edot)

    def without_observer(self) -> MemberController:
        """The same law, gains and torque limit with d̂ = 0 (a new controller)."""
        return MemberController(
            self.robot, self.law_class, self.gains, None, torque_limit=self.torque_limit
        )

    @property
    def observer_law(self) -> ObserverLaw | None:
        """The `ObserverLaw` instance it was given (None: none, or an `Observer`)."""
        obs = self.observer
        return obs.law if isinstance(obs, MemberObserver) and hasattr(obs, "law") else None
