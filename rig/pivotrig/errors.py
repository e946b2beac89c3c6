"""Exceptions of the rig.

Every message says what was expected and what came, and names the file, key or
topic concerned, so that a failure explains itself.
"""


class RigError(Exception):
    """Base of every error the rig raises on purpose."""


class ScenarioError(RigError):
    """A scenario file is unreadable or breaks the scenario contract."""


class FirmwareError(RigError):
    """The firmware process or board failed to start, answer or behave."""


class LinkError(RigError):
    """A MAVLink or CAN link could not be opened or stopped working."""


class BagError(RigError):
    """A rosbag2 bag could not be written or read as expected."""


class ExpectationError(RigError):
    """A scenario's expectations could not be evaluated."""
