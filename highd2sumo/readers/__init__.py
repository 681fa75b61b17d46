"""Dataset readers: one module per dataset, each mapping its recordings onto the road frame.

A reader module offers ``recordings(root, wanted)``, ``source_files(root, recording)``,
``carriageways(root, recording)``, ``read_recording(root, recording)`` and
``road_table(recording, direction)``, the last one returning a
:class:`highd2sumo.roadframe.RoadTable`; ``highd2sumo.convert.convert(..., reader=module)``
does the rest through ``highd2sumo.scenario_format`` (docs/formats.md, "A new dataset").
``highd``: the HighD layout (``NN_tracks.csv``, ...).
"""
