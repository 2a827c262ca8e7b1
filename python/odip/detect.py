"""The detectors of odip: load a checkpoint, predict boxes, score it with COCO AP.

Checkpoints are written by ``odip train-detector {fsod|conventional}`` (or the Rust
``FewShotModel::save`` / ``ConventionalModel::save``): ``PATH.safetensors`` + ``PATH.json``.

>>> import odip.detect
>>> model = odip.detect.load("runs/fsod")                       # doctest: +SKIP
>>> model.predict(image, supports=[crop1, crop2], category=3)   # doctest: +SKIP
[{'bbox': [x, y, w, h], 'score': 0.91, 'category_id': 3}, ...]
>>> odip.detect.evaluate("runs/fsod", "data/test")["ap"]         # doctest: +SKIP

Errors are :class:`odip.DetectorError` (an :class:`odip.OdipError`) with ``field``
naming the bad argument.

A :class:`Detector` pickles as its checkpoint's bytes (the safetensors and the config
JSON as loaded), so it crosses process boundaries (``multiprocessing``, Ray) without a
shared file system; unpickling loads those bytes, never the path again.
"""

from __future__ import annotations

import hashlib
import json
import os
from typing import Any, Union

import numpy as np

from odip import _core
from odip.errors import DetectorError

__all__ = ["Detector", "load", "evaluate"]

PathLike = Union[str, "os.PathLike[str]"]


def _rgb(a: Any, field: str) -> np.ndarray:
    if not isinstance(a, np.ndarray) or a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        got = f"{a.dtype} {a.shape}" if isinstance(a, np.ndarray) else type(a).__name__
        err = DetectorError(f"{field} must be an (H, W, 3) uint8 numpy array, got {got}")
        err.field = field
        raise err
    return a


def _supports_arg(supports: int | PathLike | None) -> str | None:
    if supports is None:
        return None
    if isinstance(supports, bool) or (isinstance(supports, int) and supports < 1):
        err = DetectorError(f"supports must be a positive number of crops or a folder, got {supports!r}")
        err.field = "supports"
        raise err
    return str(supports) if isinstance(supports, int) else os.fspath(supports)


class Detector:
    """A loaded checkpoint of either kind (``kind`` is ``"fsod"`` or ``"conventional"``).

    Use :func:`load` to make one. Inference runs on the CPU with the GIL released; one
    object may be shared between threads.
    """

    def __init__(self, path: PathLike) -> None:
        path = os.fspath(path)
        self._inner = _core.Detector(path)
        # the bytes just loaded, for pickling (read after the load succeeded, so a bad
        # path is reported by the loader, which names it)
        self._files = {ext: _read(path + ext) for ext in (".safetensors", ".json")}

    def __getstate__(self) -> dict[str, Any]:
        """The checkpoint's bytes and their sha256, never a path."""
        return {"format": 1, "files": self._files, "sha256": {k: hashlib.sha256(v).hexdigest() for k, v in self._files.items()}}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Loads the pickled checkpoint bytes (through a private temporary folder)."""
        if not isinstance(state, dict) or state.get("format") != 1:
            got = state.get("format") if isinstance(state, dict) else type(state).__name__
            raise DetectorError(f"cannot unpickle a Detector of format {got!r}; this odip reads format 1")
        files = state["files"]
        for ext, digest in state["sha256"].items():
            if hashlib.sha256(files[ext]).hexdigest() != digest:
                raise DetectorError(f"the pickled detector's {ext} bytes do not match their sha256 {digest[:12]}...: corrupted in transit")
        self._inner = _core.Detector.from_bytes(_meta_text(files[".json"]), files[".safetensors"])
        self._files = files

    @classmethod
    def from_bytes(cls, meta_json: str | bytes, safetensors: bytes) -> Detector:
        """A detector from a checkpoint's two files' contents, read from anywhere (a
        database, an object store, a Ray object): ``meta_json`` is what ``NAME.json``
        holds, ``safetensors`` what ``NAME.safetensors`` holds. Nothing touches the disk.

        Raises:
            DetectorError: The metadata does not parse, names an unknown kind, or the
                weights do not fit its architecture (the message names the tensor).
        """
        meta = _meta_text(meta_json)
        self = cls.__new__(cls)
        self._inner = _core.Detector.from_bytes(meta, bytes(safetensors))
        self._files = {".safetensors": bytes(safetensors), ".json": meta.encode()}
        return self

    @property
    def kind(self) -> str:
        return self._inner.kind

    @property
    def config(self) -> dict[str, Any]:
        """The model's ``DetectorConfig`` (``query_size``, ``support_size``, ``widths``, ...)."""
        return json.loads(self._inner.config_json())

    def predict(
        self,
        image: np.ndarray,
        supports: list[np.ndarray] | None = None,
        category: int | None = None,
    ) -> list[dict[str, Any]]:
        """Boxes in ``image`` (``(H, W, 3)`` uint8, any size), best first per category.

        Each box is ``{"bbox": [x, y, w, h], "score": float, "category_id": int}`` in the
        image's pixels (COCO results format, without ``image_id``).

        * few-shot model: ``supports`` is required, a list of ``(h, w, 3)`` uint8 crops of
          one category (any size; resized to the model's ``support_size``); boxes are
          labelled ``category`` (0 when ``None``).
        * conventional model: ``supports`` is ignored; with ``category`` only that
          category's boxes are returned.
        """
        img = _rgb(image, "image")
        crops = None if supports is None else [_rgb(s, "supports") for s in supports]
        return self._inner.predict(img, crops, category)

    def evaluate(self, data_dir: PathLike, supports: int | PathLike | None = None, seed: int = 0,
                 detections: bool = False) -> dict[str, Any]:
        """COCO AP on a dataset folder; see :func:`evaluate`."""
        return self._inner.evaluate(os.fspath(data_dir), _supports_arg(supports), seed, detections)

    def __repr__(self) -> str:
        c = self.config
        return f"Detector(kind={self.kind!r}, query_size={c['query_size']}, widths={c['widths']})"


def _meta_text(meta: str | bytes) -> str:
    if isinstance(meta, bytes):
        try:
            return meta.decode()
        except UnicodeDecodeError as e:
            raise DetectorError(f"checkpoint metadata is not UTF-8 JSON: {e}") from None
    return meta


def _read(path: str) -> bytes:
    with open(path, "rb") as f:
        return f.read()


def load(path: PathLike) -> Detector:
    """Loads the checkpoint ``path`` (``path.safetensors`` + ``path.json``)."""
    return Detector(path)


def evaluate(model_path: PathLike, data_dir: PathLike, supports: int | PathLike | None = None, seed: int = 0,
             detections: bool = False) -> dict[str, Any]:
    """Scores the checkpoint ``model_path`` on ``data_dir`` (``annotations.json`` + ``images/``).

    ``supports`` (few-shot models): ``None`` → 3 ground-truth crops a category drawn from
    ``data_dir`` with ``seed``; a number ``k`` → ``k`` crops; a dataset folder → 3 crops a
    category from it; any other folder → its ``<category id>/*.png`` crops.

    Returns the COCO summary as numbers in ``[0, 1]`` (``-1`` where undefined): ``ap``,
    ``ap50``, ``ap75``, ``ap_small`` … ``ar_large``, ``stats`` (pycocotools' twelve
    numbers in its order), ``per_category`` (a list of dicts with ``category_id``,
    ``name``, ``ap``, ``ap50``, ``ap75``, ``num_gt``), ``images_per_second``,
    ``num_detections``, ``kind``; with ``detections=True`` also ``detections`` in COCO
    results format.
    """
    return load(model_path).evaluate(data_dir, supports, seed, detections)
