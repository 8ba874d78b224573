"""Only for ``tests/services/interaction/test_transforms.py``, which imports ``apply_cloud_model``
from here and is outside the render service's tests; delete this module once that import names
:mod:`services.render.cloud_models`."""
from services.render.cloud_models import apply_cloud_model

__all__ = ["apply_cloud_model"]
