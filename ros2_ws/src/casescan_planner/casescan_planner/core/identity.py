"""Identity of a casing: a name and a stable content hash, so a plan can say what it was made for.

* a mesh file: SHA-256 of the file's bytes (the same file always gives the same hash,
  wherever it lies);
* a mesh built in memory: SHA-256 of its vertex (float64) and face (int64) arrays;
* a parametric casing (the paper's cone, a section list): SHA-256 of the canonical JSON of
  its validated definition (keys sorted, SI units, floats in shortest round-trip form), so
  a YAML file reformatted or written in millimetres keeps its hash.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

IDENTITY_SOURCES = ('mesh file', 'mesh', 'parameters', 'section list')


@dataclass(frozen=True)
class CasingIdentity:
    """Name and content hash of a casing.

    :param name: human name (the section list's ``name``, the mesh file's stem, ...).
    :param sha256: hex digest of the content (see the module docstring).
    :param source: what was hashed, one of :data:`IDENTITY_SOURCES`.
    """

    name: str
    sha256: str
    source: str

    @property
    def short(self) -> str:
        """First 12 hex digits of the hash."""
        return self.sha256[:12]

    def __str__(self) -> str:
        """Return ``name (source sha256:short)``."""
        return f'{self.name} ({self.source} sha256:{self.short})'


def hash_bytes(data: bytes) -> str:
    """SHA-256 hex digest of bytes.

    :param data: the content.
    :returns: 64 hex digits.
    """
    return hashlib.sha256(data).hexdigest()


def hash_file(path: str) -> str:
    """SHA-256 hex digest of a file's bytes, read in 1 MiB blocks.

    :param path: the file.
    :returns: 64 hex digits.
    """
    h = hashlib.sha256()
    with open(path, 'rb') as fh:
        for block in iter(lambda: fh.read(1 << 20), b''):
            h.update(block)
    return h.hexdigest()


def hash_definition(definition: Any) -> str:
    """SHA-256 of the canonical JSON of plain data (dicts, lists, str, int, float, bool).

    :param definition: the data.
    :returns: 64 hex digits.
    """
    text = json.dumps(definition, sort_keys=True, separators=(',', ':'), allow_nan=False)
    return hash_bytes(text.encode('utf-8'))


def hash_mesh_arrays(vertices: np.ndarray, faces: np.ndarray) -> str:
    """SHA-256 of a mesh's vertex and face arrays.

    :param vertices: ``(N, 3)`` positions.
    :param faces: ``(M, 3)`` vertex indices.
    :returns: 64 hex digits.
    """
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype='<f8').tobytes())
    h.update(np.ascontiguousarray(faces, dtype='<i8').tobytes())
    return h.hexdigest()
