"""The transition schema, declared once (Reverb's ``signature``, TF-Agents' trajectory spec).

One online transition is the fields of :data:`TRANSITION`, in their order on the wire: each has
a name, the dtypes it may travel as, and a shape rule. A field of a *space* has that space's
shape per transition, and its bounds when the environment declares them (``obs`` and
``next_obs`` the observation space's, ``action`` the action space's); a field without one is a
single number per transition. A batch of B transitions carries each field with B first.

Everything that handles transitions derives from this declaration, never from its own list:
the replay table's signature (``services/replay/signature.py``), the insert validation
(``validation.py``), the stored record and its JSON Schema (``records.py``), the actor's adder
(``services/actors/replay_adder.py``) and the DDPG batch (``services/learner/ddpg.py``). Each
takes a ``schema`` argument that defaults to :data:`TRANSITION`, so a variant schema (a test's)
runs the same code.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import Literal

import numpy as np

#: What a field's shape (and bounds) come from: the environment's observation or action space.
Space = Literal["observation", "action"]


@dataclass(frozen=True)
class TransitionField:
    """One field of a transition: its name, the dtypes it may travel as (numpy ``str`` form;
    the first is what a value that does not choose is packed as), and its shape rule (``space``:
    that space's shape and bounds; ``None``: one number per transition)."""

    name: str
    dtypes: tuple[str, ...]
    space: Space | None = None

    def pack_dtype(self, value: np.ndarray) -> np.dtype:
        """The dtype an adder stores ``value`` as: of its dtypes, the first of the same kind
        (integral or floating) as ``value``, else the first."""
        integral = value.dtype.kind in "iub"
        for dtype in self.dtypes:
            if (np.dtype(dtype).kind in "iub") == integral:
                return np.dtype(dtype)
        return np.dtype(self.dtypes[0])


@dataclass(frozen=True)
class TransitionSchema:
    """The fields of one transition, in their wire order."""

    fields: tuple[TransitionField, ...]

    @cached_property
    def names(self) -> tuple[str, ...]:
        """The field names in wire order (computed once: every insert asks)."""
        return tuple(field.name for field in self.fields)

    def field(self, name: str) -> TransitionField:
        """The field called ``name`` (``KeyError`` if there is none)."""
        for field in self.fields:
            if field.name == name:
                return field
        raise KeyError(f"the transition schema has no field {name!r} (it has {self.names})")

    def changed(self, field_name: str, /, **changes: object) -> TransitionSchema:
        """This schema with one field changed (``name=`` renames it, ``dtypes=``, ``space=``)."""
        self.field(field_name)  # KeyError for an unknown field
        return TransitionSchema(
            tuple(replace(f, **changes) if f.name == field_name else f for f in self.fields)  # type: ignore[arg-type]
        )

    def plus(self, field: TransitionField) -> TransitionSchema:
        """This schema with one more field at the end."""
        return TransitionSchema((*self.fields, field))


#: The transition of every online table: what actors send, replay stores and learners sample.
TRANSITION = TransitionSchema(
    (
        TransitionField("obs", ("<f4",), "observation"),
        TransitionField("action", ("<i8", "<f4"), "action"),  # discrete, or a Box
        TransitionField("reward", ("<f4",)),
        TransitionField("next_obs", ("<f4",), "observation"),
        TransitionField("terminated", ("|b1",)),  # the MDP ended: no bootstrapping past it
        TransitionField("truncated", ("|b1",)),  # a time limit: the MDP goes on
    )
)
