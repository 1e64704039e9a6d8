"""The bundled YAML profiles, installed as ``edgeseg.profiles`` (data only, no code)."""
