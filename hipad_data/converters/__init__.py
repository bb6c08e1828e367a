"""Source converters (``list units -> convert(unit) -> Clip``) and the driver that runs them into a cache."""
