"""The hand-written stubs match the runtime (mypy.stubtest), type-check, and every
public function documents itself."""

import inspect
import os
import subprocess
import sys

import pytest

import cable

HERE = os.path.dirname(__file__)


def _run(args):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, cwd=HERE)


def test_stubtest():
    pytest.importorskip("mypy")
    r = _run(["mypy.stubtest", "cable"])
    assert r.returncode == 0, r.stdout + r.stderr


def test_stubs_type_check_a_user_script():
    pytest.importorskip("mypy")
    r = _run(["mypy", "--strict", "--no-incremental", os.path.join(HERE, "typing_usage.py")])
    assert r.returncode == 0, r.stdout + r.stderr


def test_py_typed_is_installed():
    assert os.path.exists(os.path.join(os.path.dirname(cable.__file__), "py.typed"))
    assert os.path.exists(os.path.join(os.path.dirname(cable.__file__), "__init__.pyi"))


def _public_callables():
    import cable.plot

    for mod in (cable, cable.datasets, cable.thesis, cable.plot):
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name)
            if inspect.isfunction(obj):
                yield f"{mod.__name__}.{name}", obj
            elif inspect.isclass(obj) and not issubclass(obj, BaseException):
                yield f"{mod.__name__}.{name}", obj
                for attr, member in vars(obj).items():
                    if not attr.startswith("_") and (inspect.isfunction(member) or isinstance(member, (property, classmethod))):
                        yield f"{mod.__name__}.{name}.{attr}", member


def test_every_public_function_has_a_docstring():
    missing = []
    for name, obj in _public_callables():
        doc = obj.__func__.__doc__ if isinstance(obj, classmethod) else obj.__doc__
        if not doc or len(doc.strip()) < 20:
            missing.append(name)
    assert not missing, missing


@pytest.mark.parametrize(
    "func, needles",
    [
        (cable.Robot.tip, ["(N, 3 S)", "(N, 3)", "(m)"]),
        (cable.Robot.poses, ["(N, 4, 4)"]),
        (cable.Robot.section_poses, ["(N, S, 4, 4)", "eq. 5.46"]),
        (cable.Robot.backbone, ["(N, 1 + S k, 3)", "j/k"]),
        (cable.shape_from_lengths, ["(N, 3)", "(m)", "(1/m)", "(rad"]),
        (cable.lengths_from_shape, ["(N, 3)", "(rad)", "(m)"]),
        (cable.split_compression, ["(N,)", "(N, 3)"]),
        (cable.PolyModel.fit, ["(N, 3)", "(N, 4)", "c, l1, l2, l3"]),
        (cable.PolyModel.predict, ["(N, 4)"]),
        (cable.fit_planar, ["(m, n)", "m per count"]),
    ],
)
def test_docstrings_give_units_and_shapes(func, needles):
    doc = inspect.getdoc(func)
    for n in needles:
        assert n in doc, (func, n)
