-- Retention by age bounds the evaluation id instead of `created_at`: ids are UUID v7,
-- whose first 48 bits are the creation time in Unix milliseconds, big-endian, so the
-- unique index on `id` orders them by age already. The `created_at` index was a fourth
-- index page rewritten by every group commit of the evaluation writer, for a query that
-- runs once a minute; the column stays (it is reported).
DROP INDEX IF EXISTS evaluations_by_created_at;
