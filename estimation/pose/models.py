"""The converted pose models, checked against their manifest before a session is made."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from ..errors import InputError


def default_model_dir() -> Path:
    """``ACLPRESS_MODEL_DIR``, else ``build/models`` of the checkout (where ``make models`` puts them)."""
    return Path(os.environ.get("ACLPRESS_MODEL_DIR", Path(__file__).resolve().parents[2] / "build" / "models"))


class ModelStore:
    """The converted models, checked against their manifest before use."""

    def __init__(self, folder: Path | None = None) -> None:
        import onnxruntime  # noqa: PLC0415 - only pose estimation needs it

        self.folder = Path(folder) if folder else default_model_dir()
        manifest_path = self.folder / "manifest.json"
        if not manifest_path.is_file():
            raise InputError(f"pose models are missing in {self.folder}: run `make models`", field="models")
        manifest = json.loads(manifest_path.read_text())
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = int(os.environ.get("ACLPRESS_POSE_THREADS", "1"))
        self.sessions = {}
        for name, entry in manifest["models"].items():
            path = self.folder / entry["file"]
            if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != entry["sha256"]:
                raise InputError(f"pose model {entry['file']} is missing or corrupt: run `make models`", field="models")
            self.sessions[name] = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
