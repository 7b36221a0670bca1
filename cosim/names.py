"""The rule for the names of a run's instances: a scenario's plants and controllers, an SSP's components.

A name becomes part of ``instance.port`` paths, trace topics (``/plants/<name>``) and
Zenoh keys, so it is an identifier: ASCII letters, digits and ``_``, not starting with a
digit. `cosim.scenario` checks it for every name a scenario gives, `cosim.ssp` for every
component of an SSD, each at its own file's line.
"""

from __future__ import annotations

import re

INSTANCE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
