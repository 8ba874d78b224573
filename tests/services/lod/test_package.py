import subprocess
import sys


def test_package_exports_the_functions_not_submodules():
    import services.lod.selection  # noqa: F401  (the submodule first: must not shadow the function)
    from services.lod import BudgetController, CloudView, SelectionRequest, select

    assert callable(select) and select.__module__ == "services.lod.selection"
    assert BudgetController.__module__ == "services.lod.budget"
    assert CloudView.__module__ == SelectionRequest.__module__ == "services.lod.types"


def test_importing_the_types_does_not_load_numba():
    code = "import sys, services.lod, services.lod.types; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
