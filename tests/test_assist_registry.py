"""The one backend registry (assistdlo.registry) and the QP solvers on it."""

from __future__ import annotations

import pytest

from assistdlo.assist.qp import SOLVERS, ExactSolver, OSQPSolver
from assistdlo.errors import AssistDLOError, BackendUnavailable, InputError
from assistdlo.params import load_params
from assistdlo.registry import Registry


def test_names_available_and_make():
    reg: Registry[object] = Registry("widget")
    reg.register("b", lambda x=1: ("b", x))
    reg.register("a", "fractions:Fraction")  # lazy: resolved at make
    reg.register("ghost", dict, requires="assistdlo_no_such_module_xyz")
    assert reg.names() == ["a", "b", "ghost"]
    assert reg.available() == ["a", "b"]
    assert "a" in reg and "zzz" not in reg
    assert reg.make("b", x=3) == ("b", 3)
    assert reg.make("a", 1, 4) * 4 == 1
    reg.unregister("b")
    assert "b" not in reg


def test_errors_name_the_choices_and_the_install():
    reg: Registry[object] = Registry("widget")
    reg.register("ok", dict)
    reg.register("ghost", dict, requires="assistdlo_no_such_module_xyz", install="pip install ghost-pkg")
    reg.register("bare", dict, requires="assistdlo_no_such_module_abc")
    with pytest.raises(InputError, match=r"widget 'nope' is not registered; choose 'bare', 'ghost' or 'ok'") as e:
        reg.make("nope")
    assert isinstance(e.value, ValueError)
    with pytest.raises(BackendUnavailable, match=r"widget 'ghost' needs the Python package "
                       r"'assistdlo_no_such_module_xyz', which is not installed: pip install ghost-pkg") as e:
        reg.make("ghost")
    assert isinstance(e.value, AssistDLOError) and isinstance(e.value, ImportError)
    with pytest.raises(BackendUnavailable, match="pip install assistdlo_no_such_module_abc"):
        reg.make("bare")
    with pytest.raises(InputError, match="non-empty name"):
        reg.register("", dict)
    with pytest.raises(InputError, match=r"widget 'x': factory must be a callable or a 'module:attribute'"):
        reg.register("x", 42)  # type: ignore[arg-type]


def test_qp_solvers_live_in_the_registry():
    assert SOLVERS.names() == ["exact", "osqp"]
    c = load_params().sa_cbf
    exact = SOLVERS.make("exact", c)
    assert isinstance(exact, ExactSolver) and exact.rel_tol == c.infeasible_rel_tol
    osqp = SOLVERS.make("osqp", c)
    assert isinstance(osqp, OSQPSolver) and (osqp.eps, osqp.rel_tol) == (c.osqp_eps, c.infeasible_rel_tol)


def test_a_named_factory_is_imported_only_when_made():
    import subprocess
    import sys

    # a fresh interpreter: registering "module:attribute" imports nothing, making it does
    code = ("import sys\nfrom assistdlo.registry import Registry\nr = Registry('widget')\n"
            "r.register('w', 'wave:open')\nassert 'wave' not in sys.modules\n"
            "assert r.available() == ['w'] and 'wave' not in sys.modules\n"
            "import io\nw = r.make('w', io.BytesIO(), 'wb')\nassert 'wave' in sys.modules\nprint(type(w).__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "Wave_write"
