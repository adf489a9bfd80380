"""Study archives (MCAP): records and array codec, writer, reader with recovery, results, replay."""
