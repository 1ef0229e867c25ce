"""Contact laws: pure per-pair functions (normal elastic, normal dissipative, tangential).

Each law takes a :class:`~jaxdem.contact.geometry.Contact` (overlap, normal, relative
velocity, effective radius and mass) and a :class:`~jaxdem.contact.geometry.Constants`
accessor, and returns a force.  :mod:`jaxdem.contact.table` maps names to laws.
"""
from .geometry import Constants, Contact  # noqa: F401
from .table import DAMPING, NORMAL, TANGENTIAL  # noqa: F401
