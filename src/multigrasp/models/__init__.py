"""The three networks of the paper (Fig. 1): position phi, hand shape psi, certainty Phi."""
