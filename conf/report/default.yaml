# report settings
