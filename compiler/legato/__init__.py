"""Legato (issue 12): rolled crossings in contact and one continuous joint trajectory per phrase.

- `rolls`: which string changes roll (`roll_allowed`), where the note after a roll starts
  (`landing_place`), and the roll's time plan around the onset (`plan_roll`).
- `time_law`: the bow fraction b(t) of each stroke of a phrase (bow changes through zero speed at a
  non-zero acceleration, slurs continuous) and the roll phase around each roll.
- `trajectory`: a phrase's TCP poses sampled on the tick grid, IK near the previous sample, and a
  C2 joint spline as a `Trajectory` (compiler/ir/motion.py), with its marks and peak speeds.

The roll geometry itself is compiler/roll.py's (`crossing_place`, `roll_transforms`,
`double_stop_band`); nothing here duplicates it.
"""
