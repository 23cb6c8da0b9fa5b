"""The undocumented names of other libraries this package relies on, one module per library.

Each module lists what it relies on (:data:`PRIVATE_NAMES`: where, and the names) and says why no public
API serves; the code that touches those names goes through the module's functions, or, for the hooks that
subclasses override (SB3's ``_setup_model``, rl-zoo3's ``_maybe_normalize``, ...), names them in the
list. ``tests/test_internals.py`` checks every listed name against the installed libraries, so that an
upgrade that removes one fails there, naming it, rather than deep inside a training run.
"""
