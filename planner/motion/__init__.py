"""The target folding motion from the mountain/valley assignment (pipeline stage 2, eq. 7-14)."""
