"""``paper``: Algorithm 1 as the scenario configures it (the default controller).

The in-process :class:`~covcomm.loop.PaperController`, or the message-passing
:class:`~covcomm.comms.MessageController` when the scenario's messages are imperfect, robots
fail or packets are simulated (:func:`covcomm.scenario.comms.comms_active`).
"""

from __future__ import annotations

from covcomm.loop.controller import PaperController
from covcomm.teams import register

__all__ = ["PaperController"]

register("paper")(PaperController)
