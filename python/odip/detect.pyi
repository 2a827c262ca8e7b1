"""Type stubs of :mod:`odip.detect`."""

import os
from typing import Any, Union

import numpy as np
import numpy.typing as npt

PathLike = Union[str, os.PathLike[str]]

class Detector:
    def __init__(self, path: PathLike) -> None: ...
    @property
    def kind(self) -> str: ...
    @property
    def config(self) -> dict[str, Any]: ...
    def predict(
        self,
        image: npt.NDArray[np.uint8],
        supports: list[npt.NDArray[np.uint8]] | None = None,
        category: int | None = None,
    ) -> list[dict[str, Any]]: ...
    def evaluate(
        self, data_dir: PathLike, supports: int | PathLike | None = None, seed: int = 0, detections: bool = False
    ) -> dict[str, Any]: ...

def load(path: PathLike) -> Detector: ...
def evaluate(
    model_path: PathLike, data_dir: PathLike, supports: int | PathLike | None = None, seed: int = 0, detections: bool = False
) -> dict[str, Any]: ...
