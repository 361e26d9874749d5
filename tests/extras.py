"""The optional extras a test needs: skipped where an extra is not installed, but a failure
where the install promised it (``DEXGEN_REQUIRE_EXTRAS=1``, as CI sets after ``make install``)."""

import importlib
import os

import pytest

#: Set by .ci/run: every extra make install installs must be importable.
REQUIRED = os.environ.get("DEXGEN_REQUIRE_EXTRAS", "") not in ("", "0")


def need(module: str, extra: str):
    """Import ``module`` (of the extra ``extra``), or skip the test where extras are optional."""
    if REQUIRED:
        try:
            return importlib.import_module(module)
        except ImportError as exc:
            pytest.fail(f"{module} (extra [{extra}]) is not importable although make install "
                        f"installs it: {exc}", pytrace=False)
    return pytest.importorskip(module, reason=f"the {extra} extra is not installed "
                                              f"(pip install -e '.[{extra}]')")
