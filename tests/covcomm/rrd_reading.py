"""Reading a rerun recording back, for the trace tests."""

from pathlib import Path

import rerun as rr


def read_entities(path: Path) -> dict[str, list]:
    """entity path (no leading '/') → pyarrow record batches, in file order."""
    out: dict[str, list] = {}
    for chunk in rr.chunk.RrdReader(path).stream().to_chunks():
        out.setdefault(chunk.entity_path.lstrip("/"), []).append(chunk.to_record_batch())
    return out


def column(batches: list, name: str) -> list:
    """One column concatenated over the temporal (``step``-indexed) batches of an entity."""
    values: list = []
    for b in batches:
        if name in b.schema.names and "step" in b.schema.names:
            values.extend(b.column(name).to_pylist())
    return values
