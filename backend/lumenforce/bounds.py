"""`Within(bound)`: pydantic metadata that keeps a value inside one of core.limits' bounds.

Used as ``Annotated[float, Within(limits.CF_LIMIT_N)]`` by the TRIAL.toml and RIG.toml models
and the REST schemas, so all three refuse the same values with the same message ("must be in
[0.001, 10] N, got 1e-300") and the OpenAPI / JSON schema carries the same minimum and
maximum for the dashboard.
"""

from __future__ import annotations

from typing import Any, Literal, get_args, get_origin

from pydantic import BaseModel, GetCoreSchemaHandler, GetJsonSchemaHandler
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import core_schema

from lumenforce.core.limits import Bound


class Within:
    """Annotated metadata: the number must lie in ``bound`` (validated after its type)."""

    def __init__(self, bound: Bound) -> None:
        self.bound = bound

    def _check(self, value: Any) -> Any:
        if value is not None and not self.bound.contains(float(value)):
            raise ValueError(f"must be in {self.bound.describe()}, got {float(value):g}")
        return value

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler
                                     ) -> core_schema.CoreSchema:
        return core_schema.no_info_after_validator_function(self._check, handler(source))

    def __get_pydantic_json_schema__(self, schema: core_schema.CoreSchema,
                                     handler: GetJsonSchemaHandler) -> JsonSchemaValue:
        json_schema = handler(schema)
        json_schema.update(minimum=self.bound.lo, maximum=self.bound.hi)
        if self.bound.unit:
            json_schema["x-unit"] = self.bound.unit
        return json_schema


def _takes_int(annotation: Any) -> bool:
    """Whether an annotation admits an int (through Annotated, unions and Literals)."""
    if annotation is int:
        return True
    if get_origin(annotation) is Literal:
        return any(type(a) is int for a in get_args(annotation))
    return any(_takes_int(a) for a in get_args(annotation))


def integral_floats_to_int(model: type[BaseModel], name: str | None, value: Any) -> Any:
    """86.0 for an integer field is 86 (JSON and TOML writers may not keep ints; JSON Schema
    calls 86.0 an integer); anything else is left to the strict validation."""
    if type(value) is float and value.is_integer() and name in model.model_fields and \
            _takes_int(model.model_fields[name].annotation):
        return int(value)
    return value
