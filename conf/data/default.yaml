# Reader settings for `synbench ingest` (the reader is chosen by the top-level `source=`).
name: null              # dataset folder under paths.data (null: <source>-<season>)
