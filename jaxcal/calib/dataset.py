"""Old import path of the calibration dataset, kept for notebooks: see
:mod:`jaxcal.data.dataset`."""

from jaxcal.data.dataset import COLUMNS as COLUMNS
from jaxcal.data.dataset import STATUSES as STATUSES
from jaxcal.data.dataset import WALL_CLOCK as WALL_CLOCK
from jaxcal.data.dataset import CalibrationDataset as CalibrationDataset
from jaxcal.data.dataset import file_sha256 as file_sha256
from jaxcal.data.dataset import from_nico as from_nico
