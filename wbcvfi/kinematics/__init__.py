"""DQ kinematics of Pinocchio models: poses, pose/translation/rotation/line/plane/twist Jacobians
and their time derivatives, centre of mass (thesis §3, §4, §5.2.1)."""

from wbcvfi.kinematics.jacobians import *  # noqa: F401,F403
from wbcvfi.kinematics.jacobians import __all__ as _jac_all
from wbcvfi.kinematics.model import Kinematics, Site, SiteSpec

__all__ = ["Kinematics", "Site", "SiteSpec", *_jac_all]
