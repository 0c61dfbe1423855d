"""The world model: chart (land, depth, distance to shore), tracks of other vessels, snapshot."""
