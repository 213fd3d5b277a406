"""An example m2oe plugin: a reward term (:mod:`.rewards`), a policy kind (:mod:`.policy`) and a
terrain kind (:mod:`.terrain`), each registered in ``pyproject.toml``'s entry points."""
