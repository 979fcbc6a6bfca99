"""The example plug-in's own tests, as a third-party backend package writes them: the
backend it registers passes kickbench's conformance suite (kickbench.testing, by name),
and its options reach its constructor."""
import pytest

from kickbench.backends.registry import backend_info, get_backend
from kickbench.testing import conformance_tests

TestExampleConformance = conformance_tests("example")


def test_registered_with_its_options():
    info = backend_info("example")
    assert info.available, info.version
    be = get_backend("example", {"solver": "CG", "iterations": 20})
    assert (be.solver, be.iterations) == ("CG", 20)
    with pytest.raises(ValueError, match="solver must be one of"):
        get_backend("example", {"solver": "Jacobi"})
