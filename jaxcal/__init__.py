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
    "load_robot": "jaxcal.robot",
    "robot_names": "jaxcal.robot",
    # a jitted touch px (..., 2) -> simulator target (..., 3) [m] function from a model file
    "load_predictor": "jaxcal.models.io",
    # the path of a predictor that comes with jaxcal, by name ("nico_twin_m3")
    "shipped_model": "jaxcal.paths",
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
    from jaxcal.models.io import (
        load_predictor as load_predictor,
    )
    from jaxcal.paths import (
        shipped_model as shipped_model,
    )
    from jaxcal.robot import (
        RobotModel as RobotModel,
    )
    from jaxcal.robot import (
        load_nico as load_nico,
    )
    from jaxcal.robot import (
        load_robot as load_robot,
    )
    from jaxcal.robot import (
        robot_names as robot_names,
    )
