"""The values the command line offers for the compile's options.

A module without dependencies, so that `cellocc --help` builds its parser
without loading the compiler (README, Start-up); the modules that use each
value import it from here.
"""
PROFILES = ("default", "paper")
from compiler.passes.registry import PASS_NAMES  # noqa: E402,F401 (the registry's order; it imports nothing)
TIMING_POLICIES = ("recover", "strict")
CHORD_CHOICES = ("error", "double", "top", "bottom")
# --motion: legato = one continuous trajectory per phrase (compiler/legato); moves = rest-to-rest
# movej/movel (the paper's robot). The default is here alone, so that it is flipped in one place.
MOTION_CHOICES = ("legato", "moves")
DEFAULT_MOTION = "moves"
# --crossings: roll = adjacent strings in contact where the motion allows it; lift = always lifted.
CROSSING_CHOICES = ("roll", "lift")
DEFAULT_CROSSINGS = "roll"
