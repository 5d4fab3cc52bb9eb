"""The water the vehicles move in: an ocean current (:mod:`flotilla.ocean.current`)."""
