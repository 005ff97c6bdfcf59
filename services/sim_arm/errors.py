"""What the simulator refuses."""


class SimError(ValueError):
    """A request the simulator refuses (bad input or impossible now); the message says why."""


class SlotBlocked(SimError):
    """A person's move the robot is in the way of: possible once the hand has left."""
