"""The open core: laws and observers as classes of per-joint equations (`Law`,
`ObserverLaw`), registered by name (`register`), compiled into one controller step
(`dobc.members.compile`), and run by `dobc.simulate`, `dobc.compare`, `dobc.sweep` and
the CLI. The built-ins are written this way (`dobc.laws`, `dobc.observers`);
docs/extending.md is the guide.
"""

from __future__ import annotations

from typing import Any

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


def __getattr__(name: str) -> Any:
    # (imported when first asked for: the controllers import this package's `law`)
    if name == "MemberController":
        from .controller import MemberController

        return MemberController
    if name == "MemberObserver":
        from ..observers import MemberObserver

        return MemberObserver
    raise AttributeError(f"module 'dobc.members' has no attribute {name!r}")
