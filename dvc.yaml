# Placeholder: the reproduce/report issue writes the full stage graph here.
stages: {}
