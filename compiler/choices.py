"""The values the command line offers for the compile's options.

A module without dependencies, so that `cellocc --help` builds its parser
without loading the compiler (README, Start-up); the modules that use each
value import it from here.
"""
PROFILES = ("default", "paper")
PASS_NAMES = ("frontend", "strings", "bowing", "dynamics", "strokes", "crossings", "timing", "lowering")
TIMING_POLICIES = ("recover", "strict")
CHORD_CHOICES = ("error", "top", "bottom")
