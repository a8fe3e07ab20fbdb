"""The model: the equations of motion (:mod:`.dynamics`), the parameters and presets (:mod:`.params`), the
attitude conventions (:mod:`.rotations`). Pure functions and frozen data; nothing here knows of an env."""
