"""The shipped flight plans (``*.toml``), campaign specs (``campaigns/``), vehicle profiles (``vehicles/``).

Package data, importable as ``offboard.flights`` (``offboard/flights`` is a link to this directory in a
checkout; a wheel holds a copy): offboard/plans.py finds them through importlib.resources, the same way
from a checkout, an editable install and a wheel. ``flights/logs/`` (flight logs) is not shipped.
"""
