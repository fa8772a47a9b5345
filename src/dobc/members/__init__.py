"""The open core: laws and observers as classes of per-joint equations (`Law`,
`ObserverLaw`), registered by name (`register`), compiled into one controller step
(`dobc.members.compile`), and run by `dobc.simulate`, `dobc.compare`, `dobc.sweep` and
the CLI like the built-ins. docs/extending.md is the guide; `dobc.members.slotine_li`
and `dobc.members.ndob` are worked members.
"""

from __future__ import annotations

from . import ndob, slotine_li  # noqa: F401  (the built-in members, registered on import)
from .controller import MemberController, MemberObserver
from .law import (
    PRODUCTS,
    VOCABULARY,
    Law,
    ObserverLaw,
    law_names,
    observer_names,
    register,
    resolve_law,
    resolve_observer,
)

__all__ = [
    "PRODUCTS",
    "VOCABULARY",
    "Law",
    "MemberController",
    "MemberObserver",
    "ObserverLaw",
    "law_names",
    "observer_names",
    "register",
    "resolve_law",
    "resolve_observer",
]
