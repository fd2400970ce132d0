"""The preamble every hand-written LIGGGHTS test deck starts with (serial, SI, granular atoms mapped by tag)."""

PREAMBLE = """\
atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
"""
