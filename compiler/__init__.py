"""cellocc: MIDI score -> URScript for a UR5e bowing a cello."""
__version__ = "0.1.0"
