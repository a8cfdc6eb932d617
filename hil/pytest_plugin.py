"""pytest plugin of the harness (registered through the ``pytest11`` entry point).

Declares the harness' markers so ``--strict-markers`` accepts them in users' suites.
The flight fixtures and ``check_*`` functions are added by the HIL-runner work.
"""

from __future__ import annotations

import pytest

MARKERS = {
    "hil_flight": "a closed-loop flight through the HIL harness",
    "hil_scenario(name)": "the scenario a hil_flight test flies",
}


def pytest_configure(config: pytest.Config) -> None:
    for name, doc in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {doc}")
