"""(Moved: `dobc.laws.slotine_li`.)"""

from ..laws.slotine_li import SlotineLi  # noqa: F401
