"""The type stubs name exactly what the extension exports, and every export has a docstring."""

import ast
import pathlib

import dse
import dse._dse as native


def test_stubs_match_the_extension():
    stub = pathlib.Path(native.__file__).with_name("_dse.pyi")
    assert stub.exists() and stub.with_name("py.typed").exists()
    tree = ast.parse(stub.read_text())
    stubbed = {n.name for n in tree.body if isinstance(n, (ast.ClassDef, ast.FunctionDef))}
    stubbed |= {t.id for n in tree.body if isinstance(n, ast.AnnAssign) for t in [n.target]}
    exported = {name for name in dir(native) if not name.startswith("_")}
    assert exported - stubbed == set(), "exported but not in _dse.pyi"
    assert stubbed - {"__version__"} - exported == set(), "in _dse.pyi but not exported"


def test_everything_public_is_documented():
    for name in dir(native):
        if name.startswith("_"):
            continue
        item = getattr(native, name)
        assert (item.__doc__ or "").strip(), name
    assert all(hasattr(dse, n) for n in dir(native) if not n.startswith("_"))
