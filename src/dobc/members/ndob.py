"""(Moved: `dobc.observers.ndob`.)"""

from ..observers.ndob import NDOB  # noqa: F401
