"""pytest plugin that disables self-checks, to show each check's test fails without it.

``DROP_CHECK="MODULE:REGEX"`` makes every check whose name matches ``REGEX``, made while
``MODULE`` (e.g. ``ecobench.fit.throttle``) is on the call stack, pass. Run from the repository
root, for example::

    DROP_CHECK="ecobench.fit.throttle:dead_band_v_nonnegative" PYTHONPATH=tests/tools \
        python -m pytest -q -p no:cacheprovider -p dropcheck tests/unit/test_fit_throttle.py

At least one test must then fail. ``tests/tools/drop_check.sh MODULE REGEX FILES...`` does the same.
"""

import dataclasses
import os
import re
import sys

SPEC = os.environ.get("DROP_CHECK")

if SPEC:
    MODULE, PATTERN = SPEC.split(":", 1)
    RX = re.compile(PATTERN + r"$")
    import ecobench.checks as checks_module
    import ecobench.fit.selfchecks as selfchecks_module

    def _disabled(make):
        def inner(name, *args, **kwargs):
            check = make(name, *args, **kwargs)
            if RX.match(name):
                frame, modules = sys._getframe(1), set()
                while frame is not None:
                    modules.add(frame.f_globals.get("__name__"))
                    frame = frame.f_back
                if MODULE in modules:
                    return dataclasses.replace(check, passed=True)
            return check
        return inner

    for _name in ("at_most", "at_least", "within", "holds"):
        _wrapped = _disabled(getattr(checks_module, _name))
        setattr(checks_module, _name, _wrapped)
        if hasattr(selfchecks_module, _name):
            setattr(selfchecks_module, _name, _wrapped)
