"""Response models owned by the API itself (study and worker models come from schemas.status)."""

from __future__ import annotations

from typing import Generic, TypeVar

from pydantic import BaseModel, Field

T = TypeVar("T")


class Page(BaseModel, Generic[T]):
    """One page of a list: ``data`` holds this page, ``count`` the total across all pages."""

    data: list[T]
    count: int = Field(ge=0, description="total number of matching items")
