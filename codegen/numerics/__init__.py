"""Numeric modes (float64/float32/fixed) and portable math for bit-exact deployment (issue 4)."""
