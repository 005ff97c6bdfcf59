"""What a sort target of a cell is: exactly one token per slot, each an item class of the cell, null
(the slot ends empty) or "*" (don't care).

The one home of these rules: the executive refuses a request that breaks them, its OpenAPI document
states them for its cell, and a cell config is refused when its default target breaks them or a class
of it could never be written in a request. Whether the cell's books can reach a target is the sorter's
to say (the executive asks it before it takes the job).
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Annotated

from pydantic import Field

from schemas.sorter import ANY, class_problem

TargetToken = str | None  # an item class, None (must end empty) or "*" (don't care)

# Bounds on what a client may send, whatever the cell: a request is checked against them before the
# cell's own rules, so an oversized one is refused for its size and never reaches a plan.
MAX_SLOTS = 64
MAX_CLASS_LENGTH = 32
BoundedToken = Annotated[str, Field(min_length=1, max_length=MAX_CLASS_LENGTH)] | None


@dataclass(frozen=True)
class TargetRules:
    """The targets of a shelf of `slots` slots holding books of `classes` (`CellConfig.target_rules`)."""

    slots: int
    classes: tuple[str, ...]  # sorted, so that messages and the schema list them the same way each time

    @classmethod
    def of(cls, slots: int, classes: Collection[str]) -> TargetRules:
        return cls(slots, tuple(sorted(classes)))

    def problem(self, target: Sequence[TargetToken], name: str = "target") -> str | None:
        """Why `target` is no target of this cell (None: it is one), in words for a person."""
        if len(target) != self.slots:
            return f"{name} has {len(target)} slots, the shelf has {self.slots}"
        for k, token in enumerate(target):
            if token is not None and token != ANY and token not in self.classes:
                known = ", ".join(self.classes)
                return f'{name}[{k}] = {token!r} is not a known class (known: {known}, null, "*")'
        return None

    def json_schema(self) -> dict:
        """The same rules as JSON Schema, for the target array of a request (the OpenAPI document)."""
        tokens = {"anyOf": [{"type": "string", "enum": [*self.classes, ANY]}, {"type": "null"}]}
        return {"type": "array", "items": tokens, "minItems": self.slots, "maxItems": self.slots}

    def cell_problem(self) -> str | None:
        """Why a cell with this shelf and these classes could not be sent every target (None: it can)."""
        if self.slots > MAX_SLOTS:
            return f"the shelf has {self.slots} slots, a sort request takes at most {MAX_SLOTS}"
        for name in self.classes:
            problem = class_problem(name)
            if problem is None and len(name) > MAX_CLASS_LENGTH:
                problem = f"item class {name!r} is longer than a sort request takes ({MAX_CLASS_LENGTH} characters)"
            if problem is not None:
                return problem
        return None
