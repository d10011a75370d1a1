//! Writing the machine targets a design asks for.
