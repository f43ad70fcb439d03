"""The photo/video technique of McDuff & Nowara, "Warm Bodies", CHI 2021: face, masks, colour weights, composition, conditions (numpy only; no Mitsuba import)."""
