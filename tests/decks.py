"""The preamble every hand-written LIGGGHTS test deck starts with (serial, SI, granular atoms mapped by tag), and the
linear contacts without dashpots those decks use."""

PREAMBLE = """\
atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
"""


def contacts(k: str = "5000") -> str:
    """Linear ball-ball contacts of stiffness ``k`` (N/m, as written in the deck), no dashpots, friction 0.35 (no
    final newline: the deck's next line follows on its own)."""
    return f"""\
pair_style gran model hooke/stiffness tangential history
pair_coeff * *
fix m1 all property/global kn peratomtypepair 1 {k}
fix m2 all property/global kt peratomtypepair 1 {k}
fix m3 all property/global gamman peratomtypepair 1 0
fix m4 all property/global gammat peratomtypepair 1 0
fix m5 all property/global coefficientFriction peratomtypepair 1 0.35"""
