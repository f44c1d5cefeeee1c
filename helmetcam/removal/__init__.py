"""Material-removal map (Preston's law along the timed tool path): see ``helmetcam.removal.model``;
the compiled integral is ``helmetcam.removal.kernel``, the run-folder step ``helmetcam.removal.run``."""

from .model import (FOOTPRINTS, PROFILES, Footprint, RemovalOptions, RemovalResult, add_removal_arguments,  # noqa: F401
                    check_options, compute, options_from_args, options_from_cell, rim_distance, summarize,
                    vertex_areas)
