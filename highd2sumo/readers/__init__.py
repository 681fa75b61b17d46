"""Dataset readers: one module per dataset, each mapping its recordings onto the road frame.

A reader's one product is :class:`highd2sumo.roadframe.RoadTable` (one recording, one driving
direction, in the road frame); ``highd2sumo.scenario_format.write_scenario`` turns any such
table into a converted scenario. ``highd``: the HighD layout (``NN_tracks.csv``, ...).
"""
