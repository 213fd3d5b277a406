"""The locomotion task: commands, Table I observations, Table II rewards, terminations, its config
and :class:`~m2oe.core.task.env.MultiMorphEnv`, which runs them on a backend's scene."""
