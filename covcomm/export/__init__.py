"""Deployable folders from a scenario: the Robotarium submission (:mod:`covcomm.export.robotarium`)
and its admission check (:mod:`covcomm.export.robotarium_check`)."""
