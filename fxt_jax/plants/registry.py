"""The plant registry every command reads: the built-in plants and the user's own.

``register_plant`` adds a :class:`~fxt_jax.plants.plant.Plant` (checked first), ``get_plant``
looks one up by the ``plant`` name of a parameter set, and ``load_plant_file`` registers every
Plant a user's Python file defines (``--plant-file`` on every command).
"""

from __future__ import annotations

import importlib.util
import sys
import warnings
from pathlib import Path

import numpy as np

from fxt_jax.plants.library import BUILT_IN
from fxt_jax.plants.plant import Plant, PlantError, check_definition, origin_offsets

PLANTS: dict[str, Plant] = {}


def register_plant(plant: Plant, *, check: bool = True) -> Plant:
    """Add ``plant`` to the registry, so that parameter sets can name it.

    Registering the same object twice is a no-op; another plant under a taken name is a
    PlantError. With ``check`` the definition is validated (:func:`check_definition`) and a
    warning is issued where the origin is not an equilibrium (:func:`origin_offsets`).
    """
    if not isinstance(plant, Plant):
        raise PlantError(f"register_plant: expected a fxt_jax.Plant, got {type(plant).__name__}")
    taken = PLANTS.get(plant.name)
    if taken is plant:
        return plant
    if taken is not None:
        raise PlantError(
            f"plant {plant.name!r} is already registered ({taken.description or 'another plant'}); "
            "choose another name"
        )
    if check:
        check_definition(plant)
        offsets = origin_offsets(plant)
        if np.any(offsets > 1e-12):
            i = int(np.argmax(offsets))
            warnings.warn(
                f"plant {plant.name!r}: f_{i + 1}(0) + d_{i + 1}(t, 0) reaches {offsets[i]:.3g}, "
                "so the origin is not an equilibrium and max_i |x_i| cannot settle below that",
                stacklevel=2,
            )
    PLANTS[plant.name] = plant
    return plant


def get_plant(name: str) -> Plant:
    """The registered plant ``name``; ValueError naming the choices otherwise."""
    try:
        return PLANTS[name]
    except KeyError:
        raise ValueError(
            f"unknown plant {name!r}; registered: {', '.join(sorted(PLANTS))} "
            "(a plant of your own: --plant-file FILE.py, or fxt_jax.register_plant)"
        ) from None


def load_plant_file(path: str) -> list[Plant]:
    """Import the Python file ``path`` and register every :class:`Plant` it defines at module
    level (its own ``register_plant`` calls are fine too). Returns the plants, in file order.

    PlantError when the file is missing, fails to import, or defines no Plant.
    """
    file = Path(path)
    if not file.is_file():  # a device (/dev/null), a pipe or a folder is no plant file
        what = (
            "no such file"
            if not file.exists()
            else ("a folder" if file.is_dir() else "not a regular file (a device or a pipe)")
        )
        raise PlantError(
            f"--plant-file {path}: {what}; expected a Python file that defines fxt_jax.Plant "
            "objects (see docs/user-plant.py)"
        )
    module_name = f"fxt_user_plants_{abs(hash(str(file.resolve())))}"
    before = dict(PLANTS)
    if module_name in sys.modules:
        module = sys.modules[module_name]
    else:
        spec = importlib.util.spec_from_file_location(module_name, file)
        if spec is None or spec.loader is None:
            raise PlantError(f"--plant-file {path}: not an importable Python file")
        module = importlib.util.module_from_spec(spec)
        try:
            spec.loader.exec_module(module)
        except PlantError as exc:  # its own register_plant call refused a definition
            raise PlantError(f"--plant-file {path}: {exc}") from None
        except SystemExit as exc:  # sys.exit() at import: say so, never end the command
            raise PlantError(
                f"--plant-file {path}: called sys.exit({exc.code!r}) while being imported "
                "(a plant file defines plants; see docs/user-plant.py)"
            ) from None
        except Exception as exc:  # noqa: BLE001 -- a user's file can raise anything
            first = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else ""
            raise PlantError(
                f"--plant-file {path}: importing it failed: {type(exc).__name__}: {first}"
            ) from None
        sys.modules[module_name] = module
    found = [v for v in vars(module).values() if isinstance(v, Plant)]
    found += [p for name, p in PLANTS.items() if before.get(name) is not p and p not in found]
    if not found:
        raise PlantError(
            f"--plant-file {path}: defines no fxt_jax.Plant at module level "
            "(see docs/user-plant.py)"
        )
    try:
        return [register_plant(p) for p in found]
    except PlantError as exc:  # a definition that fails its checks: name the file it is in
        raise PlantError(f"--plant-file {path}: {exc}") from None


for _plant in BUILT_IN:
    register_plant(_plant, check=False)
