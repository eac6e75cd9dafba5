-- The original body of an evaluation posted in another encoding than tdsteer's JSON (an
-- ASAM OSI GroundTruth, protobuf or its JSON mapping; a WebSocket stream's message). Then
-- `request` holds the JSON snapshot it was mapped to (what the model evaluated), `original`
-- the bytes as received, raw-deflate compressed like the other bodies, and
-- `original_media_type` their media type. Both are NULL for a JSON body posted as such,
-- whose `request` is the original.
ALTER TABLE evaluations ADD COLUMN original BLOB;
ALTER TABLE evaluations ADD COLUMN original_media_type TEXT;
