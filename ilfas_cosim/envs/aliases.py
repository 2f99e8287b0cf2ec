"""The environment ids and class as first spelt ("Harbor"): still made, with a
``DeprecationWarning`` that names the new spelling, so scripts written against them keep
working while they move to the spelling the rest of the project uses ("Harbour")."""

from __future__ import annotations

import warnings

from gymnasium import Env
from gymnasium.vector import VectorEnv

RENAMED = {"ilfas/HarborSailing-v0": "ilfas/HarbourSailing-v0",
           "ilfas/HarborSailingRoute-v0": "ilfas/HarbourSailingRoute-v0"}


def _warn(old: str) -> None:
    warnings.warn(f"{old} is the old spelling of {RENAMED[old]}, the same environment; "
                  f"make {RENAMED[old]}", DeprecationWarning, stacklevel=3)


def harbor_sailing(**kwargs: object) -> Env:
    _warn("ilfas/HarborSailing-v0")
    from .sailing import make_env

    return make_env(**kwargs)


def harbor_sailing_route(**kwargs: object) -> Env:
    _warn("ilfas/HarborSailingRoute-v0")
    from .sailing import make_route_env

    return make_route_env(**kwargs)


def harbor_sailing_vector(num_envs: int = 8, **kwargs: object) -> VectorEnv:
    _warn("ilfas/HarborSailing-v0")
    from .vector import make_plain_vector

    return make_plain_vector(num_envs, **kwargs)


def harbor_sailing_route_vector(num_envs: int = 8, **kwargs: object) -> VectorEnv:
    _warn("ilfas/HarborSailingRoute-v0")
    from .vector import make_vector

    return make_vector(num_envs, **kwargs)
