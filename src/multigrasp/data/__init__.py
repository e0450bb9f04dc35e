"""The on-disk dataset format, the torch Dataset and train-time augmentation."""
