# augmentation settings
