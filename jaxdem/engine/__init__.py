"""The DEM engine: the static spec, the params and state pytrees, the contact laws, walls,
neighbour lists, the step and the run loop.

Everything here is a pure function of ``(spec, params, state)``; nothing imports the
scene, observation, output or study layers above it.
"""
