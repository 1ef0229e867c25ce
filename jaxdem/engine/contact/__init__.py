"""Contact laws: pure per-pair functions (normal elastic, normal dissipative, tangential).

Each law takes a :class:`~jaxdem.engine.contact.geometry.Contact` (overlap, normal, relative
velocity, effective radius and mass) and a :class:`~jaxdem.engine.contact.geometry.Constants`
accessor, and returns a force.  :mod:`jaxdem.engine.contact.table` maps names to laws.
"""
from jaxdem.engine.contact.geometry import Constants, Contact  # noqa: F401
from jaxdem.engine.contact.table import DAMPING, NORMAL, TANGENTIAL  # noqa: F401
