"""A trained agent in the water: one continuous swim learning online (`robofish adapt`) and the
four controllers compared on one scenario and seed (`robofish compare`)."""
