"""jaxcal: touchscreen calibration of robot arms with differentiable kinematics in JAX.

Importing jaxcal first applies the jaxlib<0.11 CPU workaround (see ``jaxcal._xla``) before JAX
starts its backend. The names that need JAX or MuJoCo (kinematics, the robot model) load on first
use, so that ``import jaxcal`` and the ``jaxcal`` command start in a fraction of a second.
"""

from typing import TYPE_CHECKING

from jaxcal import _xla

_xla.configure()

from jaxcal._lazy import lazy_exports  # noqa: E402
from jaxcal._version import __version__ as __version__  # noqa: E402
from jaxcal.errors import (  # noqa: E402
    InvalidValueError as InvalidValueError,
)
from jaxcal.errors import (  # noqa: E402
    JaxcalError as JaxcalError,
)
from jaxcal.errors import (  # noqa: E402
    ModelError as ModelError,
)
from jaxcal.errors import (  # noqa: E402
    NameNotFoundError as NameNotFoundError,
)
from jaxcal.errors import (  # noqa: E402
    ShapeError as ShapeError,
)

_EXPORTS = {
    "ForwardKinematics": "jaxcal.kinematics",
    "IKOptions": "jaxcal.kinematics",
    "IKResult": "jaxcal.kinematics",
    "IKSolver": "jaxcal.kinematics",
    "KinematicParams": "jaxcal.kinematics",
    "RobotModel": "jaxcal.robot",
    "load_nico": "jaxcal.robot",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

if TYPE_CHECKING:  # what the lazy names are, for type checkers and editors
    from jaxcal.kinematics import (
        ForwardKinematics as ForwardKinematics,
    )
    from jaxcal.kinematics import (
        IKOptions as IKOptions,
    )
    from jaxcal.kinematics import (
        IKResult as IKResult,
    )
    from jaxcal.kinematics import (
        IKSolver as IKSolver,
    )
    from jaxcal.kinematics import (
        KinematicParams as KinematicParams,
    )
    from jaxcal.robot import (
        RobotModel as RobotModel,
    )
    from jaxcal.robot import (
        load_nico as load_nico,
    )


def load_predictor(path, kind: str | None = None, *, checked: bool = False, margin_px=0.0):
    """A jitted touch px (..., 2) -> simulator target xyz (..., 3) [m] function from a model
    file; ``checked=True``: a host function that first checks every pixel (finite, on the
    screen, inside the calibrated area). See :func:`jaxcal.models.io.load_predictor`; imported
    on first use, so that ``import jaxcal`` does not load the models and calibration modules."""
    # lazy: `import jaxcal` stays free of the models and calibration stack (optax, calib)
    from jaxcal.models.io import load_predictor as load

    return load(path, kind, checked=checked, margin_px=margin_px)
