"""The user study: its design, simulated participants, and the analysis of any study, real or simulated."""
