"""Reading a ``.rrd`` recording back, for checks and tests: its entities, their components and
timelines, and the views of its blueprint."""

from __future__ import annotations


def read_recording(path) -> dict:
    """What a ``.rrd`` file holds, for checks and tests: ``{"id": recording id, "entities":
    {entity path: {"timelines": [...], "COMPONENT": [non-null values, one per row],
    "@TIMELINE": [its steps]}},
    "views": [(view class, origin), ...], "view_names": [name, ...], "timeline": the one its
    time panel opens on, "application_id": ..., "properties": {name: {field: value}}}`` (the
    views of its blueprint, in the order stored; the recording's properties, as
    ``RecordingStream.send_property`` wrote them)."""
    import pyarrow as pa
    import rerun as rr

    reader = rr.chunk.RrdReader(str(path))
    entities: dict[str, dict[str, list]] = {}
    properties: dict[str, dict] = {}
    for chunk in reader.stream().to_chunks():
        batch = chunk.to_record_batch()
        prop = chunk.entity_path.removeprefix("/__properties/")
        if prop != chunk.entity_path:  # a property: its fields are plain columns
            fields = [n for n in batch.schema.names if not n.startswith("rerun.")]
            properties[prop] = {n: batch.column(n).to_pylist()[-1] for n in fields}
            continue
        found = entities.setdefault(chunk.entity_path, {"timelines": []})
        found["timelines"].extend(t for t in chunk.timeline_names if t not in found["timelines"])
        for name in batch.schema.names:
            if ":" in name or name in chunk.timeline_names:  # a component, or "@TIMELINE"
                column = batch.column(name)
                if pa.types.is_temporal(column.type):  # log_time: nanoseconds as integers
                    column = column.cast(pa.int64())
                values = [v for v in column.to_pylist() if v is not None]
                found.setdefault(name if ":" in name else f"@{name}", []).extend(values)
    views, names, timeline = [], [], None
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            batch = chunk.to_record_batch()
            if "ViewBlueprint:class_identifier" in batch.schema.names:
                kind = batch.column("ViewBlueprint:class_identifier").to_pylist()[0][0]
                origin = batch.column("ViewBlueprint:space_origin").to_pylist()[0][0]
                views.append((kind, origin))
                name = "ViewBlueprint:display_name"
                has = name in batch.schema.names
                names.append(batch.column(name).to_pylist()[0][0] if has else "")
            if "TimePanelBlueprint:timeline" in batch.schema.names:
                timeline = batch.column("TimePanelBlueprint:timeline").to_pylist()[0][0]
    info = reader.recordings()
    return {
        "id": info[0].recording_id if info else None,
        "application_id": info[0].application_id if info else None,
        "entities": entities,
        "views": views,
        "view_names": names,
        "timeline": timeline,
        "properties": properties,
    }
