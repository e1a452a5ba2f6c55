spacing: !!python/object/apply:os.getcwd []
